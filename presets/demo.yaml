# demo: the Imaginary Coating Algorithm on 300 glued-particle glass ellipses.
#
# The paper's grain (a = 7.5 mm, b = 2.5 mm, 9 elements) and protocol (coated
# stage at e = 0.02 with coats of 3 x delta_max, then release to e = 0.2 until
# packed), on a bed small enough to finish in about a minute on 2 cores. The
# grains are softened to Y = 6.5e6 Pa throughout (a 100x longer time step than
# real glass); `make demo` runs it with frames, a movie and plots. Mindlin
# tangential friction (the default; the paper's regularised Coulomb law, integrated
# implicitly, steps at the same rule: docs/physics.md "Tangential").
name: demo
seed: 7
gravity: 9.81
container: {width: 0.15, height: 0.25}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: ellipse
    count: 300
    semi_axes: [0.0075, 0.0025]
    elements: 9
    placement: lattice
    jitter: 0.02
protocol:
  kind: ica
  ica:
    coat_factor: 3.0
    restitution: 0.02
    release: {energy_ratio: 1.0e-3, drift: 3.0e-3, window: 0.1}
stop:
  max_time: 4.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
render: {enabled: true, every: 0.04, size: [1280, 720]}
