#!/usr/bin/env bash
# The viewer's real-window test (issue 6): starts a private Xvfb server and runs tests/view.rs
# against it, on lavapipe. ci/test.sh runs this after `cargo test --release` (which builds the
# same binary, so this only links the test and runs it).
set -euo pipefail
cd "$(dirname "$0")/.."

for tool in Xvfb xdpyinfo xdotool import; do
    command -v "$tool" >/dev/null || { echo "ci/view-test.sh: $tool is missing (ci/install-deps.sh installs it)"; exit 1; }
done

# The first display number nobody holds.
n=90
while [[ -e /tmp/.X$n-lock || -e /tmp/.X11-unix/X$n ]]; do n=$((n + 1)); done
log=$(mktemp)
Xvfb ":$n" -screen 0 1024x768x24 -nolisten tcp >"$log" 2>&1 &
xvfb=$!
trap 'kill "$xvfb" 2>/dev/null || true; rm -f "$log"' EXIT
for _ in $(seq 100); do
    xdpyinfo -display ":$n" >/dev/null 2>&1 && break
    kill -0 "$xvfb" 2>/dev/null || { echo "ci/view-test.sh: Xvfb failed:"; cat "$log"; exit 1; }
    sleep 0.1
done

echo "ci: viewer window test on Xvfb :$n"
DISPLAY=":$n" STRAHL_VIEW_TEST=1 cargo test --release --test view -- --test-threads 1
