# tiny_saa: simulated annealing (gravity 5 g -> 1 g over 0.3 s) on 60 soft disks.
# For trying the SAA schedule, and for the tests.
name: tiny_saa
seed: 4
gravity: 9.81
container: {width: 0.05, height: 0.12}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {tangential: mindlin}
grains:
  - shape: disk
    count: 60
    radius: [0.0015, 0.0025]
    placement: lattice
protocol:
  kind: saa
  saa: {variant: gravity, gravity_factor: 5.0, ramp_time: 0.3}
stop:
  max_time: 1.0
  packed: {energy_ratio: 1.0e-5, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
