# spheres_ica3d: 2000 glass-like spheres packed by the ICA; compare with spheres_saa3d.yaml.
#
# The same bed as spheres_saa3d.yaml (seed, grains, box, material, packed
# criterion): radii uniform in 1.5-2.5 mm, a 50 x 50 mm box 0.2 m tall, Y
# softened to 6.5e7 Pa for speed (as paper_ica_fast.yaml), Mindlin tangential.
# Coated stage: the paper's e = 0.02 and coats of 3 x delta_max, delta_max
# from the 3-D column load at the expected depth (Love-Weber stress,
# workbench.physics coat_thickness_3d), the depth from the grains' volume over
# the floor at phi = 0.6 (protocol.ica.expected_packing's 3-D default). Release when E_k/E_ref
# < 1e-3 and phi is steady, then e = 0.2, coats removed at once, on to the
# packed criterion. Compare:
#   workbench compare presets/spheres_ica3d.yaml presets/spheres_saa3d.yaml
name: spheres_ica3d
dimension: 3
seed: 2023
gravity: 9.81
container: {shape: box, width: 0.05, depth: 0.05, height: 0.2}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: sphere
    count: 2000
    radius: [0.0015, 0.0025]
protocol:
  kind: ica
  ica:
    coat_factor: 3.0
    restitution: 0.02
    release: {energy_ratio: 1.0e-3, drift: 3.0e-3, window: 0.1, max_time: 4.0}
stop:
  max_time: 8.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.2}
measure: {every: 0.02}
