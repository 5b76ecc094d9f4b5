#!/usr/bin/env bash
# Manual smoke test: load the Skeleton Pianist VST3 in a headless Ardour 7 session (Debian
# package `ardour`: ardour7-lua + ardour-vst3-scanner, Dummy audio backend), play the
# transport and check the OSC stream the plugin sends to 127.0.0.1:9000.
# Not run by cargo test or CI. Installs nothing; all Ardour state goes to a temporary HOME.
#
# usage: tests/daw/ardour_vst3_smoke.sh [path/to/Skeleton Pianist.vst3]
# env:   SMOKE_MODE=live|anticipation|procedural (default live), SMOKE_SECONDS (default 10),
#        SMOKE_NOTES=0 (no generated notes), SMOKE_KEEP=1 (keep the temp folder and logs)
set -u
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
bundle=${1:-"$root/target/bundled/Skeleton Pianist.vst3"}
mode=${SMOKE_MODE:-live}
seconds=${SMOKE_SECONDS:-10}
notes=${SMOKE_NOTES:-1}
port=9000   # the plugin's default OSC target (not a parameter, so fixed here)
scanner=/usr/lib/ardour7/ardour-vst3-scanner

die() { echo "ardour_vst3_smoke: FAIL: $*"; exit 1; }
command -v ardour7-lua >/dev/null || die "ardour7-lua not found (Debian package ardour 7)"
[ -x "$scanner" ] || die "$scanner not found"
command -v python3 >/dev/null || die "python3 not found"
bundle=$(cd "$bundle" 2>/dev/null && pwd) || die "bundle not found: ${1:-target/bundled/Skeleton Pianist.vst3}"
so=$(ls "$bundle"/Contents/x86_64-linux/*.so 2>/dev/null | head -n1)
[ -n "$so" ] || die "no Contents/x86_64-linux/*.so in $bundle"

tmp=$(mktemp -d /tmp/ardour-vst3-smoke.XXXXXX)
listener=""
cleanup() {
	[ -n "$listener" ] && kill "$listener" 2>/dev/null
	if [ "${SMOKE_KEEP:-0}" = 1 ]; then echo "kept $tmp"; else rm -rf "$tmp"; fi
}
trap cleanup EXIT

# Private HOME/XDG dirs: Ardour scans ~/.vst3, reads its config and VST3 cache from there.
home=$tmp/home
mkdir -p "$home/.vst3" "$home/.config/ardour7/scripts" "$home/.cache" "$home/.local/share"
export HOME=$home XDG_CONFIG_HOME=$home/.config XDG_CACHE_HOME=$home/.cache XDG_DATA_HOME=$home/.local/share
cp -a "$bundle" "$home/.vst3/" || die "cannot copy the bundle"
copy="$home/.vst3/$(basename "$bundle")"
# Ardour uses a VST3 cache file (~/.cache/ardour7/vst/*.v3i) only when the module's mtime is
# strictly older, in whole seconds, than the cache file; a bundle built or copied in the same
# second as the scan is reported "Updated" in the scan log and left out of the plugin list.
find "$copy" -exec touch -h -m -d '5 seconds ago' {} +
cp "$here/smoke_notes.lua" "$home/.config/ardour7/scripts/"

LD_LIBRARY_PATH=/usr/lib/ardour7 "$scanner" -f "$copy" >"$tmp/scan.log" 2>&1 \
	|| { cat "$tmp/scan.log"; die "ardour-vst3-scanner failed"; }
ls "$home/.cache/ardour7/vst/"*.v3i >/dev/null 2>&1 || { cat "$tmp/scan.log"; die "scanner wrote no .v3i cache"; }

python3 "$here/osc_listen.py" --port "$port" --ready "$tmp/ready" --timeout $((seconds + 120)) \
	--min-rolling-seconds "$(python3 -c "print(max(1.0, $seconds - 2.5))")" \
	--json "$tmp/osc.json" --result "$tmp/result.txt" >"$tmp/osc.log" 2>&1 &
listener=$!
for _ in $(seq 50); do [ -e "$tmp/ready" ] && break; kill -0 "$listener" 2>/dev/null || break; sleep 0.1; done
[ -e "$tmp/ready" ] || { cat "$tmp/osc.log"; die "OSC listener did not start (port $port busy?)"; }

cd "$tmp" || die "cd $tmp"
SMOKE_SESSION_DIR="$tmp/session" SMOKE_OUT="$tmp/result.txt" SMOKE_SECONDS="$seconds" \
	SMOKE_MODE="$mode" SMOKE_NOTES="$notes" SMOKE_BUNDLE_DIR="$copy" \
	timeout $((seconds + 90)) ardour7-lua "$here/ardour_vst3_smoke.lua" >"$tmp/ardour.log" 2>&1
ardour_rc=$?
sleep 0.5
kill -TERM "$listener" 2>/dev/null
wait "$listener"
osc_rc=$?
listener=""

get() { sed -n "s/^$1=//p" "$tmp/result.txt" 2>/dev/null | tail -n1; }
osc_summary=$(head -n1 "$tmp/osc.log")
ardour_err=$(get error)
if [ "$ardour_rc" -ne 0 ] || [ "$(get closed)" != true ]; then
	verdict=FAIL
	sed -n '1,400p' "$tmp/ardour.log" | grep -v '^smoke:' | tail -n 20
else
	[ "$osc_rc" -eq 0 ] && verdict=PASS || verdict=FAIL
fi
[ "$verdict" = PASS ] || tail -n +2 "$tmp/osc.log"
echo "ardour_vst3_smoke: $verdict: Ardour 7 (ardour7-lua, Dummy backend) mode=$mode notes=$notes" \
	"rc=$ardour_rc${ardour_err:+ error=\"$ardour_err\"} transport=$(get transport_seconds)s" \
	"in $(get wall_seconds_rolling)s wall, latency=$(get latency_samples) samples | OSC $osc_summary"
[ "$verdict" = PASS ]
