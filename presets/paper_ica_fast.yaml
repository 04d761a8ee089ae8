# paper_ica_fast: the paper's ICA bed (paper_ica.yaml) made to finish on 2 cores.
#
# What differs from paper_ica.yaml, and why:
# - Y = 6.5e7 Pa instead of 6.5e10 (throughout): the time step is limited by
#   the 0.83 mm tip elements' Rayleigh time, 5.7e-6 s instead of 1.8e-7 s.
#   Static bottom overlaps are ~1 % of r (corrected Eq. (6)); the coat is
#   sized for this stiffness. (At 6.5e6 Pa the SAA's 10 g impact crushes the
#   bed: overlaps beyond the radius; the blow-up guard stops that run.)
# - Release on the settle criterion (E_k/E_ref < 1e-3 and phi steady over
#   0.1 s) instead of at t = 20 s: the coated bed settles within ~1-2 s here.
# - Mindlin tangential spring instead of the paper's Eq. (5) Coulomb law. The
#   Coulomb law has no sticking: a loaded bed creeps denser for as long as it
#   is loaded (phi still rising when packed), so phi measured how long each
#   protocol held its load: with it, SAA came out 0.022 denser than ICA over
#   the bed. With the spring, grains stick below mu F_n, as glass does.
# - phi in the default window (the largest square clear of walls and surface,
#   0.34 m here) instead of the paper's 100 mm square: ~150 grains, whose phi
#   scatters by ~0.01-0.02 from one random bed to the next.
# Everything else (grains, friction coefficient, e = 0.2 / 0.02, 3 x delta_max,
# packed criterion) is the paper's. Compare with paper_saa_fast.yaml:
#   workbench compare presets/paper_ica_fast.yaml presets/paper_saa_fast.yaml
name: paper_ica_fast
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
  kind: ica
  ica:
    coat_factor: 3.0
    restitution: 0.02
    release: {energy_ratio: 1.0e-3, drift: 3.0e-3, window: 0.1, max_time: 6.0}
stop:
  max_time: 10.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.2}
measure: {every: 0.05}
render: {every: 0.1}
