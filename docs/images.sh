#!/bin/sh
# Regenerates the README's pictures: two from `make demo`'s preset, two of a packed 3-D bed:
#   sh docs/images.sh        (from the repository root, after `make install`; minutes)
# docs/demo_packed.png: the last frame of the packed bed (800 x 450 px);
# docs/demo_phi.png: the run's packing-fraction plot.
set -eu
out=outputs/docs_images
rm -rf "$out"
.venv/bin/workbench run presets/demo.yaml --set 'render.size=[800,450]' --out "$out"
last=$(ls "$out"/frames/frame_*.png | tail -n 1)
cp "$last" docs/demo_packed.png
cp "$out"/packing_fraction.png docs/demo_phi.png
ls -l docs/demo_packed.png docs/demo_phi.png
# docs/images/bed3d_perspective.png, bed3d_cutaway.png: the packed bed of the 3-D spheroid
# preset (about 2000 prolate spheroids by ICA in a cylinder), by grain and cut away by height.
out3=outputs/docs_images3d
rm -rf "$out3"
.venv/bin/workbench run presets/spheroids_ica3d.yaml --no-render --out "$out3"
.venv/bin/python bench/render3d_examples.py --final "$out3"/final.npz --out docs/images
