# bidisperse: the standard bidisperse disk bed of the jamming literature -- 800 frictionless disks,
# radii r and 1.4 r in equal numbers, drawn well mixed at random and poured. O'Hern et al. (2003)
# find random close packing at phi = 0.842 with the isostatic coordination z = 4 for this mixture.
# Y = 6.5e7 Pa keeps the deepest overlaps below 1 % of r, so the bed is not compressed by its
# own weight. Packed here at phi 0.844 +- 0.002 (bulk) with z_m 4.08, in about 30 s on 2 cores:
#     workbench run presets/bidisperse.yaml --no-render
name: bidisperse
seed: 1
gravity: 9.81
container: {width: 0.12, height: 0.3}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.0}
grains:
  - shape: disk
    count: 800
    radius: {distribution: discrete, sizes: [0.0015, 0.0021], fractions: [0.5, 0.5]}
    placement: random
mixing: {solid_fraction: 0.3}
protocol: {kind: pour}
stop:
  max_time: 3.0
measure: {every: 0.01}
render: {every: 0.05, size: [640, 720]}
