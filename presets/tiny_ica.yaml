# tiny_ica: the ICA protocol on 40 soft 5-element ellipses -- seconds on 2 cores.
# For trying the coated stage and release, and for the tests.
name: tiny_ica
seed: 3
gravity: 9.81
container: {width: 0.06, height: 0.1}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
grains:
  - shape: ellipse
    count: 40
    semi_axes: [0.004, 0.0015]
    elements: 5
    placement: lattice
protocol:
  kind: ica
  ica:
    coat_factor: 3.0
    restitution: 0.02
    release: {energy_ratio: 1.0e-3, drift: 5.0e-3, window: 0.05, max_time: 0.6}
stop:
  max_time: 1.2
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
render: {every: 0.05, size: [640, 360]}
