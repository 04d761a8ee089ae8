# paper_saa_fast: the paper's SAA bed (paper_saa.yaml) made to finish on 2 cores.
#
# What differs from paper_saa.yaml, and why:
# - Y = 6.5e7 Pa instead of 6.5e10: a 32x longer time step (see paper_ica_fast);
#   at 6.5e6 Pa the 10 g impact crushes the bed (overlaps beyond the radius).
# - The gravity ramp 10 g -> 1 g takes 3.6 s instead of 36 s (ten times the
#   paper's annealing rate), so the ramp fits the 2-core budget; the slower
#   the ramp, the longer SAA takes, so this favours SAA over ICA.
# - Mindlin tangential spring instead of the paper's Coulomb law, and phi in
#   the default window: see paper_ica_fast.yaml.
# Everything else is the paper's; the packed criterion is the same as ICA's.
name: paper_saa_fast
seed: 2023
gravity: 9.81
container: {width: 0.5, height: 0.6}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: ellipse
    count: 3000
    semi_axes: [0.0075, 0.0025]
    elements: 9
    placement: lattice
    jitter: 0.01
protocol:
  kind: saa
  saa: {variant: gravity, gravity_factor: 10.0, ramp_time: 3.6}
stop:
  max_time: 10.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.2}
measure: {every: 0.05}
render: {every: 0.1}
