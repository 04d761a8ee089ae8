# tiny_disks: 60 soft glass disks poured into a 5 cm box -- a few seconds on 2 cores.
# For trying things out and for the end-to-end tests.
name: tiny_disks
seed: 1
gravity: 9.81
container: {width: 0.05, height: 0.12}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
grains:
  - shape: disk
    count: 60
    radius: [0.0015, 0.0025]
    placement: lattice
protocol: {kind: pour}
stop:
  max_time: 1.0
  packed: {energy_ratio: 1.0e-5, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
