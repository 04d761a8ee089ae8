# glass_pour: 3000 disks of real glass poured at real stiffness -- the baseline.
#
# Glass (rho = 2600 kg/m^3, Y = 6.5e10 Pa, nu = 0.25, e = 0.2, mu = 0.5,
# Mindlin tangential so that the pile can stand), radii uniform in 1.5-2.5 mm,
# in a 0.3 m wide open-top box, poured from a square lattice of 5.5 mm pitch.
# The time step follows the measured speeds (timestep.adapt): ~1.6e-7 s while
# the grains fall at ~2.5 m/s, up to 0.2 x the Rayleigh time (3.2e-7 s) as the
# bed settles.
name: glass_pour
seed: 11
gravity: 9.81
container: {width: 0.3, height: 0.35}
material: {density: 2600, young: 6.5e10, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: disk
    count: 3000
    radius: [0.0015, 0.0025]
    placement: lattice
    spacing: 0.0055
protocol: {kind: pour}
stop:
  max_time: 3.0
  packed: {energy_ratio: 1.0e-5, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005}
timestep: {adapt: true}
