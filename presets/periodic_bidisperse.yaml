# periodic_bidisperse: the bidisperse bed of presets/bidisperse.yaml with periodic sides -- 800
# frictionless disks, radii r and 1.4 r in equal numbers, drawn well mixed at random over the
# period and poured onto the floor. No side walls: nothing orders the grains into wall layers,
# and the packing fraction's window spans the whole period (no side margin). O'Hern et al.
# (2003) find random close packing of this mixture at phi = 0.842 with the isostatic z = 4.
# Packed here at phi 0.8442 +- 0.0027 (bulk, over the whole period) with z_m 4.13, no rattlers,
# at t = 0.6 s simulated (the walled bed: 0.8443 +- 0.0020, z_m 4.08):
#     workbench run presets/periodic_bidisperse.yaml --no-render
#     workbench analyze outputs/periodic_bidisperse
name: periodic_bidisperse
seed: 1
gravity: 9.81
container: {width: 0.12, height: 0.3, walls: [floor], periodic: [x]}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.0}
grains:
  - shape: disk
    count: 800
    radius: {distribution: discrete, sizes: [0.0015, 0.0021], fractions: [0.5, 0.5]}
    placement: random
mixing: {solid_fraction: 0.3}
protocol: {kind: pour}
stop:
  max_time: 3.0
measure: {every: 0.01}
render: {every: 0.05, size: [640, 720]}
