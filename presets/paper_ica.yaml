# paper_ica: the ICA run of Wang, Huang & Xuan (Powders 2023), Sec. 5, Figs. 5-6.
#
# 3000 glass ellipses (a = 7.5 mm, b = 2.5 mm, 9 elements), real stiffness
# Y = 6.5e10 Pa (nu = 0.25: the paper gives none), e = 0.2, Coulomb friction
# (Eq. (5), |F_t| = mu F_n, regularised below the slip speed 1e-4 m/s; the ramp
# is integrated implicitly, so it does not shorten the step).
# Coated stage: e = 0.02 and coats of 3 x delta_max (Eq. (6)-(7)), released at
# t = 20 s as in the paper, then real restitution until packed. A regular
# arrangement with a small random velocity so that E* is defined. At real
# stiffness the time step is ~1.6e-7 s: this is a cluster-scale run (see
# paper_ica_fast.yaml for one that finishes on 2 cores).
name: paper_ica
seed: 2023
gravity: 9.81
container: {width: 0.5, height: 0.6}
material: {density: 2600, young: 6.5e10, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: coulomb, slip_velocity: 1.0e-4}
grains:
  - shape: ellipse
    count: 3000
    semi_axes: [0.0075, 0.0025]
    elements: 9
    placement: lattice
    jitter: 0.01
protocol:
  kind: ica
  ica:
    coat_factor: 3.0
    restitution: 0.02
    release: {time: 20.0}
stop:
  max_time: 60.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.2}
measure: {window: [0.2, 0.1, 0.1, 0.1], every: 0.05}
render: {every: 0.5}
