#!/bin/sh
# Regenerates the README's two pictures from `make demo`'s preset:
#   sh docs/images.sh        (from the repository root, after `make install`; about a minute)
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
