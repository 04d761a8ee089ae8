# periodic_spheres3d: 300 glass-like spheres poured into a box that wraps in x and y.
#
# The 3-D counterpart of periodic_bidisperse: no side walls, so the bed is a
# piece of an endless layer (container.periodic: [x, y]; a sphere leaving at
# x = width comes back at x = 0, likewise along y, and contacts reach across
# the seams by the minimum image). Glass with Y softened to 6.5e7 Pa (as
# spheres_pour3d), Mindlin friction, radii uniform in 1.5-2.5 mm, in a 30 x
# 30 mm box. The lattice tower tiles the period evenly (5 x 5 a layer, 12
# layers); the spheres fall onto the floor. The window spans the whole period
# (no walls to keep clear of) and counts the spheres' images across the seams.
name: periodic_spheres3d
dimension: 3
seed: 5
gravity: 9.81
container: {shape: box, width: 0.03, depth: 0.03, height: 0.2, periodic: [x, y]}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: sphere
    count: 300
    radius: [0.0015, 0.0025]
    jitter: 0.05
protocol: {kind: pour}
stop:
  max_time: 1.5
  packed: {energy_ratio: 1.0e-5, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005}
timestep: {adapt: true}
