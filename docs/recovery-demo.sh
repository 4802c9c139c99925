#!/bin/sh
# Crash recovery and pool resize on the paper's scene (README, issue 6): the quickstart
# scene cut to 10 τe with a checkpoint every 400 steps, run three times: unbroken (A),
# with worker 1 killed by SIGKILL past step 1000 (B), and resized to 1 worker past step
# 800 (C). B and C must end with the same CSV and VTK bytes as A.
# Usage (from the repository root, after `cargo build --release`): sh docs/recovery-demo.sh [DIR]
set -e
M="$(pwd)/target/release/mss"
D="${1:-runs/recovery-demo}"
rm -rf "$D"; mkdir -p "$D"
sed -e 's/^name = "quickstart"/name = "recovery-demo"/' -e 's/^end = 60.0/end = 10.0/' \
    -e 's/^output-interval = 20.0/output-interval = 5.0/' -e 's/^average-from = 40.0/average-from = 5.0/' \
    configs/quickstart.toml > "$D/demo.toml"
printf '\n[checkpoint]\nevery-steps = 400\n' >> "$D/demo.toml"
step() { python3 -c "import json,sys;print(json.load(open(sys.argv[1]+'/status.json')).get('step',0))" "$1" 2>/dev/null || echo 0; }
wait_step() { while [ "$(step "$1")" -le "$2" ]; do sleep 1; done; }
"$M" run "$D/demo.toml" --out "$D/A" --no-progress 2> "$D/A.err"
"$M" run "$D/demo.toml" --out "$D/B" --no-progress 2> "$D/B.err" & P=$!
wait_step "$D/B" 1000
"$M" status "$D/B"
kill -9 "$(python3 -c "import json,sys;print(json.load(open(sys.argv[1]+'/status.json'))['workers'][1]['pid'])" "$D/B")"
wait $P
"$M" run "$D/demo.toml" --out "$D/C" --no-progress 2> "$D/C.err" & P=$!
wait_step "$D/C" 800
"$M" workers "$D/C" 1
wait $P
grep -h "worker lost\|rolled back\|resized\|checkpoint" "$D/B/run.log" "$D/C/run.log"
for r in B C; do for f in profiles.csv centreline.csv line_y0.csv probes.csv fluid_00002.vtu; do
  cmp "$D/A/$f" "$D/$r/$f" && echo "$r/$f identical to A"
done; done
