# The 27 000-disk benchmark pour (bench/lammps_compare.py's bed) placed at random, first 6000 steps:
# Times a random placement and its pour: `workbench run bench/random_pour.yaml --no-render`.
name: bed_27000
seed: 1
precision: f64
threads: 2
container:
  width: 0.3
  height: 2.7555
material:
  density: 2600
  young: 6500000.0
  poisson: 0.25
  restitution: 0.2
  friction: 0.5
contact:
  tangential: mindlin
grains:
- shape: disk
  count: 27000
  radius:
  - 0.0015
  - 0.0025
  placement: random
stop:
  max_time: 0.19492856
  when_packed: false
measure:
  every: 0.0487321
neighbour:
  skin: 0.0015
timestep:
  dt: 3.248809352488165e-05
engine:
  stepping: auto
