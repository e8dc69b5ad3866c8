#!/usr/bin/env bash
# One call on the NVIDIA GPU machine (see ../shared/device-vulkan.md; ci/device-prepare.sh makes
# what it carries): unpack the Vulkan loader carried in .gl/, then run the measurements named on
# the command line with the binary built here, writing under $OUT (one results.tar.gz plus info.txt). Parts that would start after
# $BUDGET seconds (default 540) are skipped and each part is cut at its own cap (CAP_<part>
# seconds, defaults in `caps` below), so a call always returns its results. FRAMES sets the seed
# table's frames per render, BENCH_SCENES its scenes, ACCURACY_SCENES the accuracy step's
# scenes, STRATEGY_SCENES the strategies', SWEEPS the sweeps (split leaf size depth) and
# SWEEP_ARGS their size, frames and scenes (default 960x540, 10 frames, the seed scenes),
# EFFECTS_FRAMES and EFFECTS_REPEATS the effects bench's frames per render and repeats (defaults
# 50 and 5).
#   ci/device-run.sh verify trace peer peer1m room sched variants crossover robustness orders seed bins bench objleaf strategies effects sweep profile accuracy selftest
# Parts run in the order named. Everything issues 4 and 7 name is measured (docs/results/README.md);
# what the calls of 2026-12-24 left (docs/results/h200-packed-nodes has the whole seed table with
# today's defaults, on the H200): the depth sweep with the sustained-clock warm-up, and, for
# issue 7's performance work, before/after runs of new builds against the current one (copy it
# to target/device/strahl-NAME and carry both; more than about four stripped builds exceed the
# 64 MiB the device tool carries, so carry them as one tar.gz and unpack it first; a build can
# also be a two-line script that runs the current one with options: ci/device-prepare.sh's
# WRAPPERS). Examples:
#   BINS_SCENES=spheres5 BINS_TRACE="all" BINS_TRACE_ARGS="--generated 1000000" PEER_GLOBAL=0 ci/device-run.sh bins peer
#   CAP_bench=400 BUDGET=560 ci/device-run.sh bench      (all 8 seed scenes took 275 s on the H200)
#   SWEEPS=depth CAP_sweep=560 BUDGET=560 ci/device-run.sh sweep
#   ci/device-run.sh room          (the driver, then the 1M room by leaf size, cut, cut price, layouts and SAH leaves; about 20 s a variant)
# The next call: the seed scenes against the driver with the build of 8b574d3 or later (the BIH
# split without the margin's sign test, with NMin/NMax, and cuts priced in large trees: every
# seed-scene batch 1.3-5.2% faster than f7e5a71 alone, docs/results/h100-split-instructions).
# Both backends over the eight seed scenes take more than 105 s, which cut the call of
# 2026-12-25 10:53 before it wrote anything:
#   BUDGET=300 CAP_peer=290 PEER_GLOBAL=0 ci/device-run.sh peer
# A control build against this one, as docs/results/h200-control did with d1ad6eb (a git worktree
# with CARGO_TARGET_DIR=target, about a minute; strip it to target/device/strahl-NAME and carry
# both; one build's eight-scene trace takes 60-100 s):
#   BUDGET=300 CAP_bins=295 BINS_SCENES=" " BINS_TRACE=all ci/device-run.sh bins
# Trace-kernel builds against this one: `variants` (docs/results/h100-stack-entries; about 21 s
# a build and schedule); tree options as wrappers there too (docs/results/h100-room-options).
# The 18:21 results were made with leaf size 4, the default until that day (now 2):
# BIH_ARGS="--leaf-size 4" passes it to every bench, trace and sweep command for rows that must
# match them, BIH_ARGS_bench (say) to one part only (`strahl accuracy` always builds the default
# tree and sweeps leaf sizes as one of its knobs). Lower BUDGET to
# what is left minus the machine's start (30 s to a minute and more).
# The glTF sample models come from ../shared/models, or from an ignored copy in .models/ carried
# along (the device machine has no ../shared); carry .fonts/ too for the charts.
set -uo pipefail
out=${OUT:-/tmp/strahl-device}
budget=${BUDGET:-540}
start=$SECONDS
mkdir -p "$out"
for f in .gl/*.deb; do dpkg -x "$f" / ; done
ldconfig
bin=./target/device/strahl; [[ -x $bin ]] || bin=./target/release/strahl
export STRAHL_CACHE_DIR=$out/cache
# The machine has no fonts, so charts need one carried along (an ignored copy in .fonts/, e.g.
# `mkdir -p .fonts && cp /usr/share/fonts/truetype/dejavu/DejaVuSans.ttf .fonts/`).
for f in .fonts/*.ttf; do [[ -f $f ]] && export STRAHL_FONT=$PWD/$f && break; done
models=${MODELS:-../shared/models}; [[ -d $models ]] || models=.models
# Headless, libGLX_nvidia's vk_icdGetInstanceProcAddr can fail to give vkCreateInstance (it
# wants a display); the same ICD entry points in libEGL_nvidia need none. So try the default
# manifest, then any other NVIDIA manifest on the machine, then one naming libEGL_nvidia.
icd=/tmp/nvidia_egl_icd.json
printf '{"file_format_version":"1.0.1","ICD":{"library_path":"libEGL_nvidia.so.0","api_version":"1.3.0"}}\n' > $icd
found=
for m in default /usr/local/nvidia/share/vulkan/icd.d/nvidia_icd.json /etc/vulkan/icd.d/nvidia_icd.json $icd; do
    if [[ $m != default ]]; then [[ -f $m ]] || continue; export VK_DRIVER_FILES=$m VK_ICD_FILENAMES=$m; fi
    if $bin info > "$out/info.txt" 2>&1; then found=$m; break; fi
    echo "ICD $m: $(tail -1 "$out/info.txt")"
done
if [[ -z $found ]]; then
    VK_LOADER_DEBUG=error,driver $bin info 2>&1 | tail -8
    ls -la /usr/share/vulkan/icd.d /usr/local/nvidia/share/vulkan/icd.d 2>&1 | head; ldconfig -p | grep -i nvidia | head
    exit 1
fi
echo "ICD: $found"
nvidia-smi --query-gpu=name,driver_version,clocks.sm,clocks.max.sm,temperature.gpu --format=csv >> "$out/info.txt" 2>&1
head -3 "$out/info.txt"
# The GPU's clocks, power and utilisation once a second through the whole call (on this shared
# machine throughput stepped 2–3× between runs seconds apart; the log tells clocks from contention).
gpu_log() { nvidia-smi --query-gpu=timestamp,clocks.sm,clocks.mem,power.draw,temperature.gpu,utilization.gpu,"$1" --format=csv -lms 1000 > "$out/gpu-log.csv" 2>&1; }
(gpu_log clocks_event_reasons.active || gpu_log clocks_throttle_reasons.active) &
left() { (( SECONDS - start < budget )); }
# Seconds a part may still run: its own cap (CAP_<part>, defaults below) or what is left of the
# budget, whichever is less. A part that overruns is cut, so the archive is always written; the
# multi-scene parts write one folder per scene, so a cut keeps the scenes done.
declare -A caps=([crossover]=240 [robustness]=200 [orders]=480 [variants]=540 [sched]=300 [bins]=120 [objleaf]=150 [verify]=30 [trace]=35 [peer]=150 [peer1m]=60 [room]=240 [bench]=200 [strategies]=180 [effects]=60 [profile]=25 [sweep]=150 [accuracy]=150 [seed]=40 [selftest]=300)
# Extra BIH options for every bench, trace and sweep command (e.g. "--leaf-size 4"): BIH_ARGS,
# or BIH_ARGS_<part> for one part (so one call can measure rows at two leaf sizes).
part_bih_args() { local v; v=$(printenv "BIH_ARGS_$1" || echo "${BIH_ARGS:-}"); read -r -a bih_args <<< "$v"; }
rem() { echo $(( budget + 30 - (SECONDS - start) )); }
cap() { local c; c=$(printenv "CAP_$1" || echo "${caps[$1]:-600}"); local r; r=$(rem); echo $(( c < r ? c : r )); }
# The seed table at 1920x1080: FRAMES frames per render (default 50), scaled to 200 in the tables.
bench_common=(--frames "${FRAMES:-50}" --repeats 3 --warmup 5 --slow-frames 5)
for what in "$@"; do
    left || { echo "skipped $what: out of time"; continue; }
    echo "== $what at $((SECONDS - start)) s"
    part_end=$(( SECONDS + $(cap "$what") ))
    part_bih_args "$what"
    # Seconds this part may still run (for parts of several commands).
    prem() { local r=$(( part_end - SECONDS )); (( r > 1 )) && echo $r || echo 1; }
    case $what in
    verify)
        # Reassignment must not change the image (each pixel owns its random stream): on this
        # GPU's subgroup size too. Bit-identical EXRs, or the sort or the permutation is wrong.
        for a in tiles bitpath morton bounce; do
            timeout $(prem) $bin render scenes/spheres5.toml -o "$out/verify-$a.exr" --width 320 --height 240 --frames 4 --assign $a 2>&1 | tail -1
        done
        for a in bitpath morton bounce; do
            cmp -s "$out/verify-tiles.exr" "$out/verify-$a.exr" && echo "verify $a: identical to tiles" || echo "verify $a: DIFFERS from tiles"
        done | tee "$out/verify.txt" ;;
    trace)
        timeout $(prem) $bin bench --trace "${bih_args[@]}" --out "$out/trace" --repeats 10 2>&1 | tail -30 ;;
    peer)
        # strahl's BIH against the driver's own acceleration structure and ray tracing pipeline
        # (src/rtpipeline.rs): same batches, Mrays/s ratio and hit cross-check in trace.md; with
        # the default (SAH) tree, then (unless PEER_GLOBAL=0) with the global heuristic's (the seed's).
        # PEER_ARGS adds options to the first (e.g. "--accel faces": no object level).
        read -r -a peer_args <<< "${PEER_ARGS:-}"
        timeout $(prem) $bin bench --trace --backend both "${bih_args[@]}" "${peer_args[@]}" --out "$out/peer" --repeats 10 2>&1 | tail -45
        [[ ${PEER_GLOBAL:-1} == 0 ]] || timeout $(prem) $bin bench --trace --backend both "${bih_args[@]}" --bih-split global --out "$out/peer-global" --repeats 10 2>&1 | tail -20 ;;
    peer1m)
        # The room with 1M random triangles (`--generated`), both backends: the ≥1M-triangle peer.
        timeout $(prem) $bin bench --trace --backend both "${bih_args[@]}" --scenes scenes/base.toml --generated 1000000 --out "$out/peer-1m" --repeats 10 2>&1 | tail -12 ;;
    room)
        # The 1M-triangle room's trace throughput (strahl's traversal) at each leaf size of
        # ROOM_LEAVES (default "2 4") with each empty cut of ROOM_CUTS (default "0.3 1": the
        # default and none), each cut price of ROOM_PRICES (default "0 2"; cut 0.3 only) and each
        # layout of ROOM_LAYOUTS (default "nodes-only padded packed packed-nodes": corners padded
        # with the nodes packed, the default since 2026-12-24; both padded; corners packed, nodes
        # padded; both packed; each run names both; `wide`: padded corners, wide records) and each SAH leaf limit of
        # ROOM_SAH_LEAVES (default "0": off; e.g. "0 4"), after the driver's once on the
        # same rays (first, so a cut run still has the ratio's denominator; the default build
        # comes next): whether the room's gap to the driver follows traversal work or memory
        # footprint (docs/results/room-1m-work-lavapipe, docs/results/cut-price-lavapipe).
        timeout $(prem) $bin bench --trace --backend rtpipeline --scenes scenes/base.toml --generated 1000000 --out "$out/room/driver" --repeats 10 > /dev/null 2>"$out/room-driver.err" || tail -2 "$out/room-driver.err"
        for l in ${ROOM_LEAVES:-2 4}; do
            for c in ${ROOM_CUTS:-0.3 1}; do
                prices=${ROOM_PRICES:-0 2}; [[ $c == 1 ]] && prices=0
                for k in $prices; do
                    for t in ${ROOM_LAYOUTS:-nodes-only padded packed packed-nodes}; do
                        # The names of the results of 2026-12-24: `packed` packs the corners only,
                        # `packed-nodes` both; `nodes-only` the nodes only.
                        case $t in
                            nodes-only) layout=(--triangle-layout padded --node-layout packed) ;;
                            packed-nodes) layout=(--triangle-layout packed --node-layout packed) ;;
                            wide) layout=(--triangle-layout padded --node-layout wide) ;;
                            *) layout=(--triangle-layout $t --node-layout padded) ;;
                        esac
                        for a in ${ROOM_SAH_LEAVES:-0}; do
                            (( a == 0 || a > l )) || continue  # a limit at or below the leaf size changes nothing
                            v=leaf$l-cut$c-price$k-$t; [[ $a == 0 ]] || v=$v-sah$a
                            (( $(prem) > 1 )) || { echo "room: skipped $v"; continue; }
                            timeout $(prem) $bin bench --trace --backend bih --leaf-size $l --bih-empty-cut $c --bih-empty-cut-price $k --bih-sah-leaf-size $a "${layout[@]}" --scenes scenes/base.toml --generated 1000000 --out "$out/room/$v" --repeats 10 > /dev/null 2>"$out/room-$v.err" || tail -2 "$out/room-$v.err"
                        done
                    done
                done
            done
        done
        ;;
    sched)
        # The trace kernel's schedules (`--trace-schedule grid|persistent`, `--trace-refill N`),
        # in order of need: the 1M room with both backends and the grid (the ratio and the hits'
        # cross-check; the backends' repeats alternate); the room with every control build
        # carried as target/device/strahl-NAME (its default trace); the room with both backends
        # and the persistent lanes at SCHED_PEER_REFILL (default 8); the seed scenes, strahl
        # alone, with the grid, the control builds and that refill; then the room at each other
        # refill of SCHED_REFILLS (default "16").
        room_scene=(--scenes scenes/base.toml --generated 1000000)
        peer_refill=${SCHED_PEER_REFILL:-8}
        persistent=(--trace-schedule persistent --trace-refill $peer_refill)
        run_trace() {  # NAME BINARY ARGS...: one trace bench into sched/NAME
            local name=$1 b=$2; shift 2
            (( $(prem) > 1 )) || { echo "sched: skipped $name"; return; }
            timeout $(prem) $b bench --trace "${bih_args[@]}" "$@" --out "$out/sched/$name" --repeats 10 > /dev/null 2>"$out/sched-$name.err" || tail -2 "$out/sched-$name.err"
        }
        if [[ ${SCHED_ROOM:-1} != 0 ]]; then  # SCHED_ROOM=0: the seed scenes only
            run_trace room-peer-grid $bin --backend both --trace-schedule grid "${room_scene[@]}"
            for b in target/device/strahl-*; do [[ -x $b ]] && run_trace "room-${b##*strahl-}" $b --backend bih "${room_scene[@]}"; done
            run_trace room-peer-$peer_refill $bin --backend both "${persistent[@]}" "${room_scene[@]}"
        fi
        run_trace seed-grid $bin --backend bih --trace-schedule grid
        for b in target/device/strahl-*; do [[ -x $b ]] && run_trace "seed-${b##*strahl-}" $b --backend bih; done
        run_trace seed-$peer_refill $bin --backend bih "${persistent[@]}"
        [[ ${SCHED_ROOM:-1} == 0 ]] || for r in ${SCHED_REFILLS:-16}; do run_trace room-$r $bin --backend bih --trace-schedule persistent --trace-refill $r "${room_scene[@]}"; done
        grep -h "room+1000000 | 1000086" "$out"/sched/*/trace.md 2>/dev/null | head -40
        ;;
    variants)
        # Before/after of trace-kernel builds on the 1M room: the driver once (the ratios'
        # denominator), then this binary (`now`) and every build carried as
        # target/device/strahl-NAME, each with the grid and with the persistent lanes (refill
        # VARIANT_REFILL, default 8; VARIANT_SCHEDULES="persistent" runs only those), strahl alone,
        # VARIANT_ROUNDS times (default 1), then `now`
        # again (`now-end`), so drift through the call shows against the first rows.
        room_scene=(--scenes scenes/base.toml --generated 1000000)
        timeout $(prem) $bin bench --trace --backend rtpipeline "${room_scene[@]}" --out "$out/variants/driver" --repeats 10 > /dev/null 2>"$out/variants-driver.err" || tail -2 "$out/variants-driver.err"
        variant() {  # NAME BINARY
            for s in ${VARIANT_SCHEDULES:-grid persistent}; do
                (( $(prem) > 1 )) || { echo "variants: skipped $1-$s"; continue; }
                timeout $(prem) $2 bench --trace --backend bih "${bih_args[@]}" --trace-schedule $s --trace-refill "${VARIANT_REFILL:-8}" "${room_scene[@]}" --out "$out/variants/$1-$s" --repeats 10 > /dev/null 2>"$out/variants-$1-$s.err" || tail -2 "$out/variants-$1-$s.err"
            done
        }
        for r in $(seq 1 "${VARIANT_ROUNDS:-1}"); do
            for b in $bin target/device/strahl-*; do
                [[ -x $b ]] || continue
                n=$(basename "$b"); n=${n#strahl-}; [[ $b == "$bin" ]] && n=now
                variant "$n-r$r" "$b"
            done
        done
        variant now-end $bin
        for f in "$out"/variants/*/trace.md; do echo "${f%/trace.md}" | sed 's|.*/||'; grep -h "room+1000000 | 1000086" "$f" | cut -d'|' -f4,6,13,14; done 2>/dev/null | head -80
        ;;
    crossover)
        # Where the persistent lanes overtake the grid (`--trace-schedule auto`'s bounds,
        # AUTO_PERSISTENT_WORK and AUTO_PERSISTENT_BALANCE in src/render/renderer.rs, were
        # placed on this part's run of 2026-12-25: docs/results/h200-crossover): the base room with clouds of
        # CROSSOVER_SIZES triangles (default 1000 to 300000: rays of about 40 to 110 work each on
        # lavapipe's quick batches), strahl alone, under the grid, the persistent lanes (refill 8)
        # and auto, each over every size in one run (trace.md has the work per ray beside each
        # row, trace.json the schedule auto chose).
        for s in grid persistent auto; do
            (( $(prem) > 1 )) || { echo "crossover: skipped $s"; continue; }
            timeout $(prem) $bin bench --trace --backend bih "${bih_args[@]}" --trace-schedule $s --scenes scenes/base.toml --generated "${CROSSOVER_SIZES:-1000,3000,10000,30000,100000,300000}" --out "$out/crossover/$s" --repeats 10 > /dev/null 2>"$out/crossover-$s.err" || tail -2 "$out/crossover-$s.err"
        done ;;
    orders)
        # The camera rays' order (`--ray-order`: rows, or the renderer's 8×8 pixel tiles, where
        # a subgroup of 32 traces an 8×4 block; the same rays either way), both backends on the
        # same buffers: the 1M room in each order of ORDERS (default "rows tiles"), then the
        # seed scenes in each.
        for what in room seed; do
            for o in ${ORDERS:-rows tiles}; do
                (( $(prem) > 1 )) || { echo "orders: skipped $what $o"; continue; }
                scenes=(); [[ $what == room ]] && scenes=(--scenes scenes/base.toml --generated 1000000)
                timeout $(prem) $bin bench --trace --backend both "${bih_args[@]}" --ray-order $o "${scenes[@]}" --out "$out/orders/$what-$o" --repeats 10 > /dev/null 2>"$out/orders-$what-$o.err" || tail -2 "$out/orders-$what-$o.err"
            done
        done ;;
    robustness)
        # What strahl's robustness knobs cost against the driver (`--robustness robust|f32|fast`),
        # both backends on the same rays: each of ROBUSTNESS (default "fast robust") on
        # ROBUSTNESS_ARGS (default the 1M room: "--scenes scenes/base.toml --generated 1000000").
        read -r -a robustness_args <<< "${ROBUSTNESS_ARGS:---scenes scenes/base.toml --generated 1000000}"
        for r in ${ROBUSTNESS:-fast robust}; do
            (( $(prem) > 1 )) || { echo "robustness: skipped $r"; continue; }
            timeout $(prem) $bin bench --trace --backend both "${bih_args[@]}" --robustness $r "${robustness_args[@]}" --out "$out/robustness/$r" --repeats 10 > /dev/null 2>"$out/robustness-$r.err" || tail -2 "$out/robustness-$r.err"
            grep -h "^| [a-z]" "$out/robustness/$r/trace.md" 2>/dev/null | cut -c1-160 | head -16
            grep -h "Register Count" "$out/robustness/$r/trace.md" 2>/dev/null | head -1
        done ;;
    seed)
        timeout $(prem) env STRAHL=$bin LINEAR_FRAMES=16 ci/seed-times.sh > "$out/seed-times.md" 2>&1; cat "$out/seed-times.md" ;;
    bins)
        # Before/after on one machine in one call: setups (1) and (5) of the seed table on
        # BINS_SCENES (default spheres5) from this binary (`now`), then from every one carried as
        # target/device/strahl-NAME (builds of other commits, or option wrappers); with each, the
        # render kernel's shader statistics (registers) from a small profile, and for the builds
        # BINS_TRACE names (NAME, `now`, or `all`) strahl's trace throughput (`bench --trace
        # --backend bih`, to set against one peer run; BINS_TRACE_ARGS adds options to it, e.g.
        # "--generated 1000000" for the 1M-triangle room).
        # The current build first: a part cut by its cap still has the rows the others are set
        # against (on 2026-12-24 the cap cut `now`, run last, and the first call's rows had none).
        read -r -a bins_trace_args <<< "${BINS_TRACE_ARGS:-}"
        for b in $bin target/device/strahl-*; do
            [[ -x $b ]] || continue
            n=$(basename "$b"); n=${n#strahl-}; [[ $b == "$bin" ]] && n=now
            for s in ${BINS_SCENES:-spheres5}; do
                (( $(prem) > 1 )) || { echo "bins: skipped $n $s"; continue; }
                timeout $(prem) $b bench --setups 1,5 --out "$out/bins/$n/$s" "${bench_common[@]}" --scenes scenes/$s.toml > /dev/null 2>"$out/bins-$n-$s.err" || tail -2 "$out/bins-$n-$s.err"
            done
            (( $(prem) > 1 )) && timeout $(prem) $b profile scenes/spheres5.toml --width 256 --height 256 --frames 1 --out "$out/bins/$n/profile" > /dev/null 2>"$out/bins-$n-profile.err"
            if [[ " ${BINS_TRACE:-} " == *" $n "* || ${BINS_TRACE:-} == all ]] && (( $(prem) > 1 )); then
                timeout $(prem) $b bench --trace --backend bih "${bih_args[@]}" "${bins_trace_args[@]}" --out "$out/bins/$n/trace" --repeats 10 > /dev/null 2>"$out/bins-$n-trace.err" || tail -2 "$out/bins-$n-trace.err"
            fi
        done ;;
    objleaf)
        # Setup (1) with object-BIH leaves of OBJECT_LEAF_SIZES instances (one run each), and
        # with the scene flattened, on scenes of 9 to 67 instances.
        objleaf_scenes=(scenes/monkey.toml scenes/spheres1.toml scenes/spheres3.toml scenes/spheres5.toml "$models/2CylinderEngine/glTF/2CylinderEngine.gltf")
        for l in ${OBJECT_LEAF_SIZES:-2 4 8 16 32 64} flatten; do
            (( $(prem) > 1 )) || { echo "objleaf: skipped $l"; continue; }
            if [[ $l == flatten ]]; then o=(--bih-instances flatten); else o=(--object-leaf-size $l); fi
            timeout $(prem) $bin bench --setups 1 "${o[@]}" --frames 20 --repeats 3 --warmup 3 --scenes "${objleaf_scenes[@]}" --out "$out/objleaf/$l" > /dev/null 2>"$out/objleaf-$l.err" || tail -2 "$out/objleaf-$l.err"
        done ;;
    bench)
        for s in ${BENCH_SCENES:-base cube monkey spheres1 spheres2 spheres3 spheres4 spheres5}; do
            (( $(prem) > 1 )) || { echo "bench: skipped $s"; continue; }
            timeout $(prem) $bin bench --out "$out/bench/$s" "${bench_common[@]}" "${bih_args[@]}" --scenes scenes/$s.toml > /dev/null 2>"$out/bench-$s.err" || tail -2 "$out/bench-$s.err"
        done ;;
    strategies)
        # Every strategy in both kernels on the seed scenes and a 1M-triangle room (issue 3's table),
        # one scene per run so that a cut keeps the scenes done (`room` is the base room with a
        # cloud of 1M random triangles; its run measures `base` again).
        for s in ${STRATEGY_SCENES:-room spheres5 monkey base cube spheres1 spheres2 spheres3 spheres4}; do
            (( $(prem) > 1 )) || { echo "strategies: skipped $s"; continue; }
            if [[ $s == room ]]; then scene=(--scenes scenes/base.toml --generated 1000000); else scene=(--scenes scenes/$s.toml); fi
            timeout $(prem) $bin bench --strategies "${bih_args[@]}" "${scene[@]}" --width 1280 --height 720 --frames 10 --repeats 3 --warmup 3 --out "$out/strategies/$s" > /dev/null 2>"$out/strategies-$s.err" || { echo "strategies: $s cut or failed"; tail -2 "$out/strategies-$s.err"; }
        done ;;
    sweep)
        # One folder per sweep, the quickest first, so a cut keeps the sweeps done.
        for k in ${SWEEPS:-split leaf size depth}; do
            (( $(prem) > 1 )) || { echo "sweep: skipped $k"; continue; }
            read -r -a sweep_args <<< "${SWEEP_ARGS:---width 960 --height 540 --frames 10 --repeats 3 --warmup 3}"
            timeout $(prem) $bin bench --sweep $k "${bih_args[@]}" "${sweep_args[@]}" --out "$out/sweep-$k" > /dev/null 2>"$out/sweep-$k.err" || tail -3 "$out/sweep-$k.err"
        done ;;
    profile)
        for a in tiles morton; do
            timeout $(prem) $bin profile scenes/spheres5.toml --width 1920 --height 1080 --frames 4 --assign $a --out "$out/profile-$a" > /dev/null 2>"$out/profile-$a.err" || tail -3 "$out/profile-$a.err"
        done ;;
    effects)
        timeout $(prem) $bin bench --effects --models-dir "$models" --width 1920 --height 1080 --frames "${EFFECTS_FRAMES:-50}" --repeats "${EFFECTS_REPEATS:-5}" --warmup 5 --out "$out/effects" > /dev/null 2>"$out/effects.err" || tail -3 "$out/effects.err" ;;
    selftest)
        # The hard-case suite at full size on this GPU (robust and fast variants; the CPU reference
        # is the workstation's, so --gpu-only): what docs/results/accuracy-selftest-full-*-lavapipe.txt
        # is for lavapipe.
        timeout $(prem) $bin selftest --full --fast --gpu-only > "$out/selftest-full.txt" 2>&1; echo "selftest: rc $?"; tail -5 "$out/selftest-full.txt" ;;
    accuracy)
        # Issue 4's results: three seed scenes and two sample models, full size (640x480, 8192-spp
        # reference), 3 seeds per row.
        for s in ${ACCURACY_SCENES:-scenes/cube.toml "$models/Duck/glTF-Binary/Duck.glb" scenes/monkey.toml scenes/spheres1.toml "$models/2CylinderEngine/glTF/2CylinderEngine.gltf"}; do
            (( $(prem) > 1 )) || { echo "accuracy: skipped $s"; continue; }
            n=$(basename "${s%.*}")
            timeout $(prem) $bin accuracy "$s" --repeats 3 --out "$out/accuracy-$n" > /dev/null 2>"$out/accuracy-$n.err" || tail -2 "$out/accuracy-$n.err"
        done ;;
    esac
done
pkill -f 'nvidia-smi --query-gpu=timestamp' 2>/dev/null
rm -rf "$out/cache"
# Everything travels back in one archive (the device tool returns at most 8 files).
(cd "$out" && tar czf /tmp/results.tar.gz . && find . -mindepth 1 -not -name info.txt -delete && mv /tmp/results.tar.gz .)
echo "total $((SECONDS - start)) s"; ls "$out"
