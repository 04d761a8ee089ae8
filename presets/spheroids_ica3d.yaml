# spheroids_ica3d: about 2000 prolate spheroids packed by the ICA in a cylinder.
#
# Each grain a prolate spheroid of semi-axes a = 3 mm, b = c = 1.5 mm (aspect
# 2) as 5 spheres on its axis (workbench.shapes3d.make_prolate), mass and
# inertia of the target spheroid (shape_model: target): 10 000 elements.
# Y softened to 6.5e6 Pa throughout (as bench/pour3d.py's 3-D pours; static
# overlaps at the bottom ~0.7 % of r); about 0.6 s of simulated time: a 0.26 m
# fall, the coated bed's settling, the release's. Measured on 2 cores: packed
# at t = 0.57 s after 614 s, phi 0.671, z_m 6.04 (the step is held at 2.8e-6 s
# by the stability of the dashpots, 0.4 x the contact rule's).
# Coats of 1.2 x delta_max (as glass_ica.yaml), delta_max from the 3-D column
# load at the expected depth (Love-Weber stress, C = 4 / (3 Z <n_z^2>);
# workbench.physics coat_thickness_3d); the depth from the grains' volume over
# the floor at phi = 0.6 (protocol.ica.expected_packing's 3-D default), ~33 mm. Coated stage e = 0.02;
# release when E_k/E_ref < 1e-3 and phi is steady, then e = 0.2 and coats
# removed at once, on to the packed criterion. A cylinder of radius 30 mm,
# 0.3 m tall (the lattice tower, ~50 grains a layer, stands 0.26 m), open top,
# gravity along -z.
name: spheroids_ica3d
dimension: 3
seed: 7
gravity: 9.81
container: {shape: cylinder, radius: 0.03, height: 0.3, lid: false}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: prolate
    count: 2000
    semi_axes: [0.003, 0.0015]
    elements: 5
    shape_model: target
protocol:
  kind: ica
  ica:
    coat_factor: 1.2
    restitution: 0.02
    release: {energy_ratio: 1.0e-3, drift: 2.0e-3, window: 0.1, max_time: 0.8}
stop:
  max_time: 1.5
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
timestep: {adapt: true}
