# hopper3d: 400 glass-like spheres poured into a hopper -- a cylinder whose lower part
# is a cone down to an outlet, standing on a floor.
#
# container.funnel: the engine's cone wall (kind 2) about the cylinder's axis, half
# angle 30 deg from the axis, the outlet of radius 4 mm (D/d ~ 2.3 for the mean grain),
# 2 mm above the floor: a gap narrower than the smallest grain (3 mm), so the floor
# closes the outlet (a hopper with its gate shut; with a wider gap the grains that run
# out roll on the floor for seconds, and rolling resistance, which would stop them,
# has no LAMMPS export). The cone meets the 25 mm mantle at its rim,
# z = 0.002 + (0.025 - 0.004) / tan 30 deg = 38.4 mm. The lattice tower starts above the
# rim, inside the cylinder; the grains fall into the cone and fill it to about 30 mm
# (the cone holds ~740 such grains at phi = 0.6 up to its rim). Glass (rho = 2600 kg/m^3, nu = 0.25,
# e = 0.2, mu = 0.5, Mindlin tangential) with Y softened to 6.5e7 Pa as
# spheres_pour3d.yaml, for a ~30x longer time step. Radii uniform in 1.5-2.0 mm (by
# number). The bed stays in the cone, below the rim where the default window (the
# cylinder part, analysis3d's funnel_rim) starts, so measure.window is a box in the
# cone: |x|, |y| < 7 mm, z in 16-26 mm (its corners 9.9 mm from the axis, where the
# cone's radius is 12.1 mm at the box's foot; the surface near 30 mm). Its phi keeps the
# layering of the cone's wall a grain away: a hopper's figure, not a bulk one.
#   workbench run presets/hopper3d.yaml
#   workbench export runs/hopper3d lammps     (the cone as fix wall/gran/region on a region cone)
name: hopper3d
dimension: 3
seed: 7
gravity: 9.81
container:
  shape: cylinder
  radius: 0.025
  height: 0.15
  funnel: {half_angle: 30, outlet: 0.004, height: 0.002}
material: {density: 2600, young: 6.5e7, poisson: 0.25, restitution: 0.2, friction: 0.5}
contact: {damping: tsuji, tangential: mindlin}
grains:
  - shape: sphere
    count: 400
    radius: [0.0015, 0.002]
protocol: {kind: pour}
stop:
  max_time: 2.0
  packed: {energy_ratio: 1.0e-5, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005, window: [-0.007, -0.007, 0.016, 0.014, 0.014, 0.010]}
timestep: {adapt: true}
render: {every: 0.05, size: [720, 720]}
