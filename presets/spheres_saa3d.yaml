# spheres_saa3d: the bed of spheres_ica3d.yaml packed by the SAA (gravity variant).
#
# Everything but the protocol is spheres_ica3d.yaml's (seed, 2000 spheres of
# radii uniform in 1.5-2.5 mm, the 50 x 50 mm box, Y = 6.5e7 Pa, the packed
# criterion). Gravity starts at 10 g and is ramped uniformly to 1 g over 3.6 s
# (ten times the paper's annealing rate, as paper_saa_fast.yaml: the slower the
# ramp, the longer SAA takes, so this favours SAA over ICA).
name: spheres_saa3d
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
  kind: saa
  saa: {variant: gravity, gravity_factor: 10.0, ramp_time: 3.6}
stop:
  max_time: 8.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.2}
measure: {every: 0.02}
