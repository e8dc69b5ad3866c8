#!/usr/bin/env bash
# The test command the README gives, run from the project root.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo test --release
# strahl view in a real window under Xvfb (issue 6).
ci/view-test.sh
