# spheres_pour3d: 3000 glass-like spheres poured into an open-top box -- the 3-D baseline.
#
# Glass (rho = 2600 kg/m^3, nu = 0.25, e = 0.2, mu = 0.5, Mindlin tangential
# so that the pile can stand) but Y softened to 6.5e7 Pa, as the 2-D *_fast
# presets do, for a ~30x longer time step. Radii uniform in 1.5-2.5 mm (by
# number), in a 60 x 60 mm box 0.2 m tall, z up, gravity along -z. The grains
# start at rest on the 3-D lattice tower (workbench.bed3d: a pitch of the
# largest diameter + 10 %, 100 a layer, 30 layers) in random orientations, and
# fall onto the floor. At phi ~ 0.6 the bed stands ~50 mm deep.
name: spheres_pour3d
dimension: 3
seed: 11
gravity: 9.81
container: {shape: box, width: 0.06, depth: 0.06, height: 0.2, lid: false}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: sphere
    count: 3000
    radius: [0.0015, 0.0025]
protocol: {kind: pour}
stop:
  max_time: 3.0
  packed: {energy_ratio: 1.0e-5, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005}
timestep: {adapt: true}
