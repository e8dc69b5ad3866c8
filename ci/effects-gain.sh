#!/usr/bin/env bash
# GPU time per frame of the über-kernel (--effects all) against the scene-specialised one
# (--effects auto, the default), for every seed scene, a point-lit variant of `base` (generated
# here: no seed scene has punctual lights, which bounce rule 2 of docs/effects.md is about) and
# a few ../shared/models files. Timings come from the renderer's GPU timestamps; each scene runs
# REPEATS times each way, alternating, and the fastest of each is kept (the least disturbed by
# whatever else the machine does). Prints a Markdown document; run from the project root:
#
#   cargo build --release && ci/effects-gain.sh > docs/results/effects-lavapipe.md
#
# Environment: WIDTH (160), HEIGHT (120), FRAMES (8), BOUNCES (5), REPEATS (3), DEVICE (the
# default device), STRAHL (target/release/strahl).
set -euo pipefail
bin=${STRAHL:-target/release/strahl}
width=${WIDTH:-160}
height=${HEIGHT:-120}
frames=${FRAMES:-8}
bounces=${BOUNCES:-5}
repeats=${REPEATS:-3}
device_arg=()
if [[ -n ${DEVICE:-} ]]; then device_arg=(--device "$DEVICE"); fi
out=$(mktemp -d)
trap 'rm -rf "$out"' EXIT
# Pipeline caches go to the scratch directory, not the user's home.
export STRAHL_CACHE_DIR=$out/cache

# base.toml with its ceiling panel dark and a point light under it instead.
sed -e '/^emission = /d' scenes/base.toml > "$out/base-point.toml"
cat >> "$out/base-point.toml" <<'EOF'

[[lights]]
kind = "point"
position = [0.0, 2.5, -0.5]
intensity = [6.0, 5.5, 4.5]
EOF

models=../shared/models
scenes=(scenes/{base,cube,monkey,spheres1,spheres2,spheres3,spheres4,spheres5}.toml "$out/base-point.toml")
for m in Duck/glTF-Binary/Duck.glb 2CylinderEngine/glTF-Binary/2CylinderEngine.glb \
         EmissiveStrengthTest/glTF-Binary/EmissiveStrengthTest.glb BoxTextured/glTF-Binary/BoxTextured.glb; do
    [[ -f $models/$m ]] && scenes+=("$models/$m")
done

# ms/frame of one render, from the "(GPU x ms/frame)" that `strahl render` prints.
ms_per_frame() {
    local line
    line=$("$bin" render "$1" -o "$out/img.png" --width "$width" --height "$height" --frames "$frames" \
        --bounces "$bounces" --effects "$2" "${device_arg[@]}" 2>&1 | tail -n 1)
    sed -nE 's/.*\(GPU ([0-9.]+) ms\/frame\).*/\1/p' <<<"$line" | grep . || { echo "no GPU time in: $line" >&2; exit 1; }
}

info=$("$bin" info)
dev_index=${DEVICE:-}
if [[ -z $dev_index ]]; then
    # The device `render` picks by default: the first discrete GPU, else the first device.
    dev_line=$(grep -m1 'DISCRETE_GPU' <<<"$info" || grep -m1 '^device 0:' <<<"$info")
else
    dev_line=$(grep -m1 "^device $dev_index:" <<<"$info")
fi

echo "# Specialised vs über-kernel: GPU ms/frame"
echo
echo "- date: $(date -u '+%Y-%m-%d %H:%M UTC')"
echo "- device: ${dev_line#device *: }"
echo "- render: ${width}x${height}, $frames frames, $bounces bounces, accel bih; fastest of $repeats runs each way"
echo "- command: \`WIDTH=$width HEIGHT=$height FRAMES=$frames BOUNCES=$bounces REPEATS=$repeats ci/effects-gain.sh\`"
# A CPU driver shares the cores with everything else: say how busy the machine was.
echo "- load average at start (1, 5, 15 min): $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo unknown) on $(nproc 2>/dev/null || echo '?') cores"
echo
echo "| scene | materials | emitters | über (--effects all) | specialised (auto) | gain |"
echo "|---|---|---|---|---|---|"
for s in "${scenes[@]}"; do
    fx=$("$bin" info "$s" | sed -n '/^effects:/,$p')
    materials=$(awk '/^  materials/ {sub(/^  materials +/, ""); print; exit}' <<<"$fx")
    emitters=$(awk '/^  emitters/ {sub(/^  emitters +/, ""); print; exit}' <<<"$fx")
    best_all=""; best_auto=""
    for ((r = 0; r < repeats; r++)); do
        # Alternate which mode goes first, so a drift in machine load favours neither.
        if ((r % 2 == 0)); then
            a=$(ms_per_frame "$s" all); b=$(ms_per_frame "$s" auto)
        else
            b=$(ms_per_frame "$s" auto); a=$(ms_per_frame "$s" all)
        fi
        best_all=$(awk -v x="$a" -v y="$best_all" 'BEGIN { print (y == "" || x < y) ? x : y }')
        best_auto=$(awk -v x="$b" -v y="$best_auto" 'BEGIN { print (y == "" || x < y) ? x : y }')
    done
    name=$(basename "$s"); name=${name%.*}
    [[ $s == "$out/base-point.toml" ]] && name="base, point light instead of the panel"
    gain=$(awk -v a="$best_all" -v b="$best_auto" 'BEGIN { printf "%+.1f%%", 100 * (a - b) / a }')
    printf '| %s | %s | %s | %.3f ms | %.3f ms | %s |\n' "$name" "$materials" "$emitters" "$best_all" "$best_auto" "$gain"
done
echo
echo "- load average at end: $(cut -d' ' -f1-3 /proc/loadavg 2>/dev/null || echo unknown)"
echo
echo "Gain = (über − specialised) / über. Both render the same image (tests/effects.rs)."
