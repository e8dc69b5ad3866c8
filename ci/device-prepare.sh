#!/usr/bin/env bash
# Prepares what a call of ci/device-run.sh carries to the NVIDIA GPU machine, which has no Vulkan
# loader, no fonts, no ../shared and builds nothing: the stripped release binary
# (target/device/strahl), the loader's .deb (.gl/), the sample models (.models/) and a chart font
# (.fonts/). Then call the device tool with carry [".gl", "target/device", ".models", ".fonts"].
# WRAPPERS="NAME:OPTIONS ..." also writes target/device/strahl-NAME, a two-line script that runs
# the binary with OPTIONS appended, for `ci/device-run.sh bins` to set against it, e.g.
#   WRAPPERS="price2:--bih-empty-cut-price=2 sahleaf4:--bih-sah-leaf-size=4" ci/device-prepare.sh
# (OPTIONS without spaces: write `--flag=value`; several flags as NAME:--a=1,--b=2).
# Commit first: the binary records the revision it was built from ("-dirty" with changes).
set -euo pipefail
cd "$(dirname "$0")/.."
git diff --quiet HEAD -- src glsl build.rs Cargo.toml || echo "note: uncommitted changes; the binary will say -dirty" >&2
cargo build --release
mkdir -p target/device
strip -o target/device/strahl target/release/strahl
for w in ${WRAPPERS:-}; do
    name=${w%%:*}; opts=${w#*:}
    printf '#!/bin/sh\nexec ./target/device/strahl "$@" %s\n' "${opts//,/ }" > "target/device/strahl-$name"
    chmod +x "target/device/strahl-$name"
    echo "wrapper target/device/strahl-$name: strahl ... ${opts//,/ }"
done
if ! ls .gl/libvulkan1_*.deb > /dev/null 2>&1; then
    lists=$(mktemp -d); mkdir -p .gl "$lists/partial"
    o=(-oAPT::Architecture=amd64 -oAPT::Architectures=amd64 "-oDir::State::Lists=$lists")
    apt-get "${o[@]}" update > /dev/null
    (cd .gl && apt-get "${o[@]}" download libvulkan1)
fi
[[ -d .models ]] || cp -r ../shared/models .models
mkdir -p .fonts
[[ -f .fonts/DejaVuSans.ttf ]] || cp /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf .fonts/
# Ignored, so that they travel only as carried paths.
for p in /.gl/ /.models/ /.fonts/; do grep -qxF "$p" .git/info/exclude 2>/dev/null || echo "$p" >> .git/info/exclude; done
echo "ready: $(./target/device/strahl --version), revision $(git rev-parse --short=12 HEAD)"
