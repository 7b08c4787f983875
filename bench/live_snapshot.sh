#!/usr/bin/env bash
# bench/live_snapshot.sh OUT.png [--at S] [--size WxH] -- COSIM RUN ARGS...
# A screenshot of a run's live view mid-run: `cosim run ARGS --live web` (the web viewer
# that cosim starts), opened in headless Chromium while the run goes, captured S seconds
# (default 30) after the page was opened. Then the run is stopped (SIGINT) and the viewer
# and Chromium too. Needs Debian's chromium (apt-get install -y chromium fonts-dejavu-core)
# and the project's venv (the rerun CLI). A private venv for the websocket client is kept
# in ${XDG_CACHE_HOME:-$HOME/.cache}/rerun-snapshot (as /work/shared/tools/rerun-snapshot).
# Example (the README's picture):
#   bench/live_snapshot.sh docs/img/live_paper_13uav.png -- scenarios/paper_13uav.toml \
#       --telemetry-out 127.0.0.1:14550 --out runs/live --overwrite --no-report
set -euo pipefail
[ $# -ge 2 ] || { sed -n 2,11p "$0"; exit 2; }
out=$1; shift
at_s=30; size=1600,1000
while [ $# -gt 0 ] && [ "$1" != "--" ]; do case $1 in
  --at) at_s=$2; shift 2;; --size) size=${2/x/,}; shift 2;;
  *) echo "unknown option $1"; exit 2;; esac; done
[ "${1:-}" = "--" ] || { echo "expected -- COSIM RUN ARGS"; exit 2; }
shift
command -v chromium >/dev/null || { echo "chromium missing: apt-get install -y chromium fonts-dejavu-core"; exit 2; }
venv=${XDG_CACHE_HOME:-$HOME/.cache}/rerun-snapshot
[ -x "$venv/bin/python" ] || { python3 -m venv "$venv" && "$venv/bin/pip" -q install websocket-client; }
free_port() { python3 -c 'import socket; s=socket.socket(); s.bind(("127.0.0.1",0)); print(s.getsockname()[1])'; }
wport=$(free_port); gport=$(free_port); cport=$(free_port)
tmp=$(mktemp -d); pids=()
cleanup() {
  for p in "${pids[@]}"; do kill -INT -- -"$p" 2>/dev/null || true; done; sleep 1
  viewer=$(sed -n 's/.*(pid \([0-9]*\),.*/\1/p' "$tmp/run.err" | head -1)
  [ -n "$viewer" ] && kill "$viewer" 2>/dev/null || true
  for p in "${pids[@]}"; do kill -9 -- -"$p" 2>/dev/null || true; done; rm -rf "$tmp"; }
trap cleanup EXIT
setsid python -m cosim run "$@" --live web --live-port "$wport" --live-data-port "$gport" \
  >"$tmp/run.out" 2>"$tmp/run.err" & pids+=($!)
# the page's address, once cosim has printed it (the data decides, not a clock)
for _ in $(seq 600); do grep -q "^  http://" "$tmp/run.err" && break; sleep 0.2; done
url=$(grep -m1 "^  http://" "$tmp/run.err" | tr -d ' ')
[ -n "$url" ] || { cat "$tmp/run.err"; exit 1; }
setsid chromium --headless=new --no-sandbox --use-angle=swiftshader --enable-unsafe-swiftshader --enable-webgl \
  --ignore-gpu-blocklist --window-size="$size" --user-data-dir="$tmp/profile" \
  --remote-debugging-port="$cport" about:blank >"$tmp/chromium.log" 2>&1 & pids+=($!)
"$venv/bin/python" - "$cport" "$url&persist=0" "$at_s" "$out" <<'PY'
import base64, json, sys, time, urllib.request
import websocket
port, url, wait_s, out = sys.argv[1], sys.argv[2], float(sys.argv[3]), sys.argv[4]
for _ in range(100):
    try:
        tabs = json.load(urllib.request.urlopen(f"http://127.0.0.1:{port}/json")); break
    except OSError:
        time.sleep(0.2)
page = next(t for t in tabs if t.get("type") == "page")
ws = websocket.create_connection(page["webSocketDebuggerUrl"], timeout=120, suppress_origin=True)
n = 0
def call(method, **params):
    global n
    n += 1; ws.send(json.dumps({"id": n, "method": method, "params": params}))
    while True:
        m = json.loads(ws.recv())
        if m.get("id") == n:
            if "error" in m: raise SystemExit(f"{method}: {m['error']}")
            return m.get("result")
call("Page.navigate", url=url); time.sleep(wait_s)
png = base64.b64decode(call("Page.captureScreenshot", format="png")["data"])
open(out, "wb").write(png); print(f"wrote {out} ({len(png)} bytes) from {url}")
PY
echo "run still going at the screenshot: $(grep -c . "$tmp/run.out" >/dev/null; kill -0 "${pids[0]}" 2>/dev/null && echo yes || echo no)"
