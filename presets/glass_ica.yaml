# glass_ica: the bed of glass_pour.yaml packed by the ICA, finished at real stiffness.
#
# Coated stage: Y softened to 6.5e6 Pa (a ~50x longer time step), e = 0.02,
# coats of 1.2 x delta_max sized for the softened overlap at the estimated bed
# depth (corrected Eq. (6)-(7)): thinner coats leave less to collapse at
# release (3 x delta_max took 298 s against 224 s for 1.2, same phi within
# 0.001; outputs/glass_sweep). Release when E_k/E_ref < 1e-3 and phi steady:
# the settled soft bed keeps a slow breathing mode (period ~0.03 s) whose
# energy decays over ~1 s without moving the grains. Then real Y = 6.5e10 Pa,
# e = 0.2 and time step, coats removed at once; the run goes on at real
# stiffness until the same packed criterion as glass_pour holds. Both presets
# adapt dt to the measured speeds (timestep.adapt).
# protocol.ica.finish (Cundall's local damping after the release) stays off:
# on this bed at 300 grains it packed no sooner (0.97 to 1.22 x the CPU time)
# and looser (phi lower by 0.0004 to 0.013); bench/results/finish_speed.json.
# protocol.ica.stiffen_time (Y raised in log to the real one over that time, the coats
# following delta_max(Y)) stays off too: at 800 grains (box 0.08 m) it packed in 0.82 x the
# steps of the instant release only with stop.packed.window_periods: 5 (both relaxed to the
# same phi within 0.001), and in 1.03 x the steps with this window; bench/results/glass_finish.json.
name: glass_ica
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
protocol:
  kind: ica
  ica:
    coat_factor: 1.2
    restitution: 0.02
    young: 6.5e6
    release: {energy_ratio: 1.0e-3, drift: 1.0e-3, window: 0.1, max_time: 2.5}
stop:
  max_time: 3.0
  packed: {energy_ratio: 1.0e-5, drift: 1.0e-3, window: 0.05}
measure: {every: 0.005}
timestep: {adapt: true}
