# spheroids_ica3d: about 2000 prolate spheroids packed by the ICA in a cylinder.
#
# Each grain a prolate spheroid of semi-axes a = 3 mm, b = c = 1.5 mm (aspect
# 2) as 5 spheres on its axis (workbench.shapes3d.make_prolate), mass and
# inertia of the target spheroid (shape_model: target); 10 000 elements in
# all, sized to pack in about a minute on 2 cores. Glass-like, Y = 6.5e7 Pa
# (as the 2-D *_fast presets) and 6.5e6 Pa in the coated stage (as
# glass_ica.yaml: a ~3x longer step while the coats carry the bed).
# Coats of 1.2 x delta_max, delta_max from the 3-D column load at the expected
# depth (Love-Weber stress, C = 4 / (3 Z <n_z^2>); workbench.physics
# coat_thickness_3d); the depth from the grains' volume over the floor at
# phi = 0.6 (protocol.ica.expected_packing: the 2-D default 0.82 would
# underestimate a 3-D bed's depth). Release when E_k/E_ref < 1e-3 and phi is
# steady, then real Y, e = 0.2 and coats removed at once, on to the packed
# criterion. A cylinder of radius 25 mm, 0.4 m tall (the lattice tower of 34
# grains a layer stands 0.39 m), open top, gravity along -z; the bed ~48 mm deep.
name: spheroids_ica3d
dimension: 3
seed: 7
gravity: 9.81
container: {shape: cylinder, radius: 0.025, height: 0.4, lid: false}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.5}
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
    young: 6.5e6
    expected_packing: 0.6
    release: {energy_ratio: 1.0e-3, drift: 2.0e-3, window: 0.1, max_time: 2.0}
stop:
  max_time: 3.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
timestep: {adapt: true}
