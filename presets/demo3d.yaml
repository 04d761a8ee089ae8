# demo3d: 1200 prolate spheroids packed by the ICA in a box, the short 3-D demo.
#
# Grains: prolate spheroids of semi-axes a = 3.75 mm, b = c = 2.5 mm (aspect 1.5), each 5 spheres
# on its axis (workbench.shapes3d.make_prolate, union 0.96 of the spheroid), mass, inertia and
# volume of the target spheroid (shape_model: target): 6000 elements. Bigger and rounder than
# spheroids_ica3d.yaml's (aspect 2, smallest sphere 0.75 mm): the smallest sphere here is 1.67 mm,
# and the time step scales with it; aspect 1.5 stands the random-orientation lattice tower
# (pitch 1.1 x the bounding diameter, workbench.bed3d) at a lattice solid fraction of 0.18
# against 0.10, so the tower is 19 layers, 0.16 m, and its top grains fall about 0.16 s.
# A 70 x 70 mm box, 0.25 m tall, open top, gravity along -z: the bed is 40 mm deep (the grains'
# volume over the floor at phi = 0.6), so the default window (2 grain sizes clear of the walls,
# floor and surface) is 40 x 40 mm, about 10 mm high: a demo's window, not a study's.
# Y softened to 6.5e6 Pa throughout (as spheroids_ica3d.yaml and bench/pour3d.py): the static
# overlap at the bed's bottom is 0.75 % of an element's radius (Hertz column load, Love-Weber
# stress: workbench.physics column_overlap_3d, the coats' own rule); impacts of the fall reach
# 3-4 %.
# Coated stage: coats of 1.2 x delta_max (as spheroids_ica3d.yaml), e = 0.1 (the paper's 0.02
# damps harder than needed and its dashpots bound the step: the per-body stability sum of c/m
# scales with |beta|, 0.59 at e = 0.1 against 0.78 at 0.02); release when E_k/E_ref < 1e-3 and
# phi is steady over 0.05 s, at the latest at t = 0.6 s; then e = 0.2, coats removed at once, on
# to the packed criterion (E_k/E_ref < 1e-4, phi within 2e-3 over 0.05 s).
# The step: the contact rule's (1/50 of the Hertz contact time at the adapted speed) is about
# 9e-6 s, but the dashpots' per-body stability (timestep.damping_number over the largest sum of
# c/m over one grain's contacts) falls from 4e-5 s in the tower to 3.7e-6 s as the bed closes
# (measured at timestep.factor 0.25), and binds: most steps are taken at that bound.
# Measured, `workbench run presets/demo3d.yaml --no-render` on the idle 2-core VM with its kernels
# cached: packed at t = 0.45 s after 118 229 steps, the whole process 64 s (61.6 s of it the run;
# 95 s in another try, the VM's drift); phi 0.630 +- 0.004 (3 slabs of the fallback window), z_m
# 5.48, no rattlers, nematic P2 0.13. The steps, held by the dashpots' stability at 2.6-3.9e-6 s,
# are what the run costs (bench/profile3d.py presets/demo3d.yaml --states 0.15 0.3).
# The numerics check, on a quarter of the bed (300 grains in a 35 x 35 mm box: the same depth),
#   workbench run presets/demo3d.yaml --no-render --set grains.0.count=300 --set container.width=0.035 \
#       --set container.depth=0.035 --set timestep.factor=F
# phi 0.6219 +- 0.0100 at F = 1 and 0.6209 +- 0.0054 at F = 0.25, z_m 5.46 and 5.68 (summary.json's
# structure; the window is 3 slabs of a 20 mm box).
name: demo3d
dimension: 3
seed: 11
gravity: 9.81
container: {shape: box, width: 0.07, depth: 0.07, height: 0.25}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: prolate
    count: 1200
    semi_axes: [0.00375, 0.0025]
    elements: 5
    shape_model: target
protocol:
  kind: ica
  ica:
    coat_factor: 1.2
    restitution: 0.1
    release: {energy_ratio: 1.0e-3, drift: 2.0e-3, window: 0.05, max_time: 0.6}
stop:
  max_time: 1.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.05}
measure: {every: 0.01}
timestep: {adapt: true}
