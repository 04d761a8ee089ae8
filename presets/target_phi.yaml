# target_phi: 160 soft glass disks (radii 1.5-2.5 mm) poured into an 8 cm box -- about 5 s a run on 2 cores.
# The bed for `workbench target`, which finds the value of one parameter that packs it to the phi asked:
#   workbench target target_phi --phi 0.82 --out outputs/target_phi
# searches material.friction over [0, 1] (this bed packs to phi 0.84 frictionless, 0.81 at friction 1,
# each the mean of three seeds; one seed scatters by about 0.01 about them),
# prints a line a run, and writes runs.csv (value, seed, phi, packed, wall time), target.json (the
# search), target.png (phi against the friction, the target and its band) and target.yaml, the preset
# found: `workbench run outputs/target_phi/target.yaml` packs the same bed to the same phi again.
# --tol sets the band (default 0.005); --seeds 3 averages three beds per value where one seed
# scatters by more than the band; --key material.restitution (or, with protocol.kind: ica,
# protocol.ica.friction, the default there, protocol.ica.coat_factor, protocol.ica.restitution)
# searches another parameter, --range LO,HI another interval.
name: target_phi
seed: 5
gravity: 9.81
container: {width: 0.08, height: 0.14}
material: {density: 2600, young: 6.5e6, poisson: 0.25, restitution: 0.2, friction: 0.5}
grains:
  - shape: disk
    count: 160
    radius: [0.0015, 0.0025]
    placement: lattice
protocol: {kind: pour}
stop:
  max_time: 1.5
  packed: {energy_ratio: 1.0e-5, drift: 2.0e-3, window: 0.1}
measure: {every: 0.01}
