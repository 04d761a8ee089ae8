# rain3d: 300 soft spheres rain into a 40 x 40 mm box at 3000 grains/s and settle under gravity (pour).
#
# The grains enter from a slab above the finished bed's expected top (rain.region's default: the
# box's whole floor, 4 grain diameters high, 2 above that top; each grain's bounding sphere inside
# the side walls), each batch when the last has fallen through it (rain.every's default, as LAMMPS
# fix pour), at 0.2 m/s downward, in uniformly random orientations from the seed, until the group's
# count has entered (LIGGGHTS fix insert/rate/region, LAMMPS fix pour). The run cannot count as
# packed while grains still enter.
name: rain3d
dimension: 3
seed: 7
gravity: 9.81
container: {shape: box, width: 0.04, depth: 0.04, height: 0.06}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: sphere
    count: 300
    radius: [0.0015, 0.002]
    placement: rain
    rain:
      rate: 3000
      velocity: [0.0, 0.0, -0.2]
      until: count
protocol: {kind: pour}
stop:
  max_time: 1.0
  packed: {energy_ratio: 1.0e-4, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005}
timestep: {adapt: true}
