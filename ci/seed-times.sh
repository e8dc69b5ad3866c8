#!/usr/bin/env bash
# Render time of every seed scene at 640x480, 5 bounces, with --accel bih (16 frames) and
# --accel linear (16 frames for the small scenes; 1 frame for spheres1..5, whose linear scan takes
# minutes per frame on a CPU driver). Prints a Markdown table; run from the project root after
# `cargo build --release`:   ci/seed-times.sh > docs/results/seed-times-lavapipe.md
set -euo pipefail
bin=${STRAHL:-target/release/strahl}
out=$(mktemp -d)
echo "| scene | vertices | triangles | BIH build (faces + objects) | BIH nodes | accel bih, 16 frames | accel linear | linear frames |"
echo "|---|---|---|---|---|---|---|---|"
for s in ${SCENES:-base cube monkey spheres1 spheres2 spheres3 spheres4 spheres5}; do
    info=$($bin info scenes/$s.toml)
    verts=$(awk '/^ *vertices/ {print $2; exit}' <<<"$info")
    tris=$(awk '/^ *triangles/ {print $2; exit}' <<<"$info")
    faces=$(grep "BIH over faces" <<<"$info")
    objects=$(grep "BIH over objects" <<<"$info")
    fn=$(sed -E 's/.*: *([0-9]+) nodes.*/\1/' <<<"$faces"); on=$(sed -E 's/.*: *([0-9]+) nodes.*/\1/' <<<"$objects")
    fms=$(sed -E 's/.*, ([0-9.]+) ms/\1/' <<<"$faces"); oms=$(sed -E 's/.*, ([0-9.]+) ms/\1/' <<<"$objects")
    bih=$($bin render scenes/$s.toml -o $out/$s.png --width 640 --height 480 --bounces 5 --frames 16 --accel bih 2>&1 | sed -E 's/.*: ([0-9.]+) s.*/\1/')
    lf=${LINEAR_FRAMES:-16}
    case $s in spheres*) lf=1 ;; esac
    # lavapipe refuses linear scans past its loop limit (see README): report that, not a time.
    if lin_out=$($bin render scenes/$s.toml -o $out/$s-linear.png --width 640 --height 480 --bounces 5 --frames $lf --accel linear 2>&1); then
        lin="$(sed -E 's/.*: ([0-9.]+) s.*/\1/' <<<"$lin_out" | tail -1) s"
    else
        lin="refused: ${lin_out#strahl: error: }"; lin=${lin%%;*}
    fi
    echo "| $s | $verts | $tris | $fms + $oms ms | $fn + $on | $bih s | $lin | $lf |"
done
rm -rf "$out"
