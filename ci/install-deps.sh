#!/usr/bin/env bash
# Installs what a fresh Debian 12 machine lacks to build and test strahl headless:
# lavapipe (Mesa's CPU Vulkan driver), the Vulkan loader and validation layer, and what
# shaderc's vendored C++ build needs (cmake, ninja, python3, a C++ compiler), and a font for
# the labels of benchmark plots.
set -euo pipefail

packages=(mesa-vulkan-drivers libvulkan1 vulkan-validationlayers cmake ninja-build python3 g++ pkg-config fonts-dejavu-core
    # strahl view's window test (ci/view-test.sh): an X server, screenshots, key presses, and the
    # X libraries winit loads at run time.
    xvfb x11-utils imagemagick xdotool libx11-xcb1 libxcursor1 libxrandr2 libxi6 libxkbcommon-x11-0)
missing=()
for p in "${packages[@]}"; do
    dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if ((${#missing[@]})); then
    echo "ci: installing ${missing[*]}"
    sudo=""
    [[ $(id -u) -ne 0 ]] && sudo="sudo"
    export DEBIAN_FRONTEND=noninteractive
    $sudo apt-get update -qq
    $sudo apt-get install -y -qq --no-install-recommends "${missing[@]}"
fi
