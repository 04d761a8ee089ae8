# paper_saa: the SAA run the ICA paper compares with (Sec. 5, Fig. 6; after Huang).
#
# The same 3000 glass ellipses as paper_ica.yaml, real stiffness and e = 0.2
# throughout, Coulomb friction as paper_ica.yaml (slip speed 1e-4 m/s, the
# ramp implicit); gravity exaggerated 10 x and lowered at a uniform rate to 1 g
# over 36 s, then held until packed. At real stiffness the time step is
# ~1.6e-7 s: a cluster-scale run (see paper_saa_fast.yaml).
name: paper_saa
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
  kind: saa
  saa: {variant: gravity, gravity_factor: 10.0, ramp_time: 36.0}
stop:
  max_time: 60.0
  packed: {energy_ratio: 1.0e-4, drift: 2.0e-3, window: 0.2}
measure: {window: [0.2, 0.1, 0.1, 0.1], every: 0.05}
render: {every: 0.5}
