#!/bin/sh
# Install the Debian packages named as arguments when they are missing.
# As root it installs them with apt-get; otherwise it says what to run and goes on
# (the workbench itself reports a missing Vulkan driver clearly when it renders).
missing=""
for p in "$@"; do
    dpkg -s "$p" >/dev/null 2>&1 || missing="$missing $p"
done
[ -z "$missing" ] && exit 0
if [ "$(id -u)" = "0" ] && command -v apt-get >/dev/null 2>&1; then
    echo "installing Debian packages:$missing"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null && apt-get install -y -qq --no-install-recommends $missing >/dev/null \
        || { echo "apt-get could not install:$missing" >&2; exit 1; }
else
    echo "note: these Debian packages are missing:$missing" >&2
    echo "      install them with: sudo apt-get install -y$missing" >&2
    echo "      (without libvulkan1 + mesa-vulkan-drivers, rendering is unavailable; use --no-render)" >&2
fi
exit 0
