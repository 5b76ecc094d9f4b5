#!/usr/bin/env bash
# The Ardour 7 smoke test (tests/tests/daw_ardour.rs) by hand, e.g. on the release bundle:
#
#   tests/daw/ardour_vst3_smoke.sh ["target/bundled/Skeleton Pianist.vst3"] [live|anticipation|procedural]
#
# Without a bundle it tests the workspace's test build. Prints one line per mode (frames over
# UDP, timing errors, latency, exported frames). Needs Debian's `ardour` package.
set -euo pipefail
root=$(cd "$(dirname "$0")/../.." && pwd)
if [ $# -ge 1 ] && [ -n "$1" ]; then
	PIANIST_DAW_TEST_VST3=$(cd "$1" && pwd)
	export PIANIST_DAW_TEST_VST3
fi
filter=${2:-}
cd "$root"
exec cargo test --workspace --locked --test daw_ardour -- --nocapture ${filter:+"_${filter}_"}
