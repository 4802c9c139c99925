#!/usr/bin/env bash
# Fault injection: kills, stalls, double runs, corrupt checkpoints and deleted outputs on
# a run with two micro-worker processes (the Oldroyd-B start-up scene, 12 τe, 2308 steps,
# a checkpoint every 200 steps), each against an unbroken reference run; prints a table of
# outcomes. Exit status 1 if any outcome is not the expected one.
# Usage, from the repository root: bash docs/fault-injection.sh [DIR]
# (MSS=path/to/mss picks the binary; default target/release/mss, built if missing.)
set -u
M="${MSS:-$(pwd)/target/release/mss}"
[ -x "$M" ] || cargo build --release --bin mss
D="${1:-runs/fault-injection}"
rm -rf "$D"; mkdir -p "$D"
C="$D/scene.toml"
sed -e 's/^end = 30.0/end = 12.0/' -e '0,/^name = .*/s//name = "faults"/' configs/startup-oldroyd-b.toml > "$C"
printf '\n[checkpoint]\nevery-steps = 200\n\n[coupling]\nstep-timeout = 6.0\n' >> "$C"
RUN=("$M" run "$C" --workers 2 --no-progress)
FAIL=0
ROWS=()
row() { ROWS+=("$(printf '| %-44s | %-44s | %-52s | %s |' "$1" "$2" "$3" "$4")"); [ "$4" = ok ] || FAIL=1; }
step() { python3 -c "import json,sys;print(json.load(open(sys.argv[1]+'/status.json')).get('step',0))" "$1" 2>/dev/null || echo 0; }
wait_step() { local t=0; while [ "$(step "$1")" -le "$2" ] && [ $t -lt 600 ]; do sleep 0.2; t=$((t+1)); done; }
wpid() { python3 -c "import json,sys;print(json.load(open(sys.argv[1]+'/status.json'))['workers'][int(sys.argv[2])]['pid'])" "$1" "$2"; }
same() { for f in centreline.csv profiles.csv line_y0.csv fluid_00012.vtu; do cmp -s "$D/ref/$f" "$1/$f" || return 1; done; }
events() { python3 -c "import json,sys;print(' '.join(sorted({json.loads(l)['event'] for l in open(sys.argv[1]+'/events.jsonl')})))" "$1" 2>/dev/null; }


"${RUN[@]}" --out "$D/ref" 2> "$D/ref.err" || { echo "the reference run failed: $D/ref.err"; exit 1; }

# 1. A worker killed by SIGKILL: the run rolls back and ends with the reference outputs.
"${RUN[@]}" --out "$D/kill-worker" 2> "$D/kill-worker.err" & P=$!
wait_step "$D/kill-worker" 500; kill -9 "$(wpid "$D/kill-worker" 1)"; wait $P; rc=$?
ev=$(events "$D/kill-worker")
[ $rc = 0 ] && same "$D/kill-worker" && [[ $ev == *worker-lost* ]] && [[ $ev == *rolled-back* ]] && r=ok || r=FAIL
row "worker SIGKILL at step ~500" "recovered, outputs = reference" "rc $rc; events: worker-lost, rolled-back; $( same "$D/kill-worker" && echo identical || echo differ)" $r

# 2. The macro killed by SIGKILL, then `mss resume`.
"${RUN[@]}" --out "$D/kill-macro" 2> "$D/kill-macro.err" & P=$!
wait_step "$D/kill-macro" 700; kill -9 $P; wait $P 2>/dev/null
"$M" resume "$D/kill-macro" --no-progress 2>> "$D/kill-macro.err"; rc=$?
[ $rc = 0 ] && same "$D/kill-macro" && r=ok || r=FAIL
row "macro SIGKILL at step ~700, mss resume" "resumed, outputs = reference" "resume rc $rc; $( same "$D/kill-macro" && echo identical || echo differ)" $r

# 3. A worker stopped (SIGSTOP) for 4 s, then continued: the run logs its wait (every
#    step-timeout/2 = 3 s) and goes on.
"${RUN[@]}" --out "$D/stall" 2> "$D/stall.err" & P=$!
wait_step "$D/stall" 500; W=$(wpid "$D/stall" 0); kill -STOP "$W"; sleep 4; kill -CONT "$W"; wait $P; rc=$?
[ $rc = 0 ] && same "$D/stall" && grep -q "waiting" "$D/stall/run.log" && r=ok || r=FAIL
row "worker SIGSTOP 4 s, SIGCONT (timeout 6 s)" "logged wait, completes, outputs = reference" "rc $rc; $(grep -c waiting "$D/stall/run.log") wait lines; $( same "$D/stall" && echo identical || echo differ)" $r

# 4. A worker stopped for longer than coupling.step-timeout: lost, rolled back.
"${RUN[@]}" --out "$D/stall-long" 2> "$D/stall-long.err" & P=$!
wait_step "$D/stall-long" 500; W=$(wpid "$D/stall-long" 0); kill -STOP "$W"; wait $P; rc=$?; kill -9 "$W" 2>/dev/null
ev=$(events "$D/stall-long")
[ $rc = 0 ] && same "$D/stall-long" && [[ $ev == *worker-lost* ]] && r=ok || r=FAIL
row "worker SIGSTOP past the step timeout (6 s)" "lost (timeout), recovered, outputs = reference" "rc $rc; events: $(echo "$ev" | grep -o 'worker-lost\|rolled-back' | tr '\n' ' ')" $r

# 5. A second run into the directory of a live run: refused with the live run's pid.
"${RUN[@]}" --out "$D/double" 2> "$D/double.err" & P=$!
wait_step "$D/double" 100
"${RUN[@]}" --out "$D/double" 2> "$D/double2.err"; rc=$?; wait $P; rc1=$?
[ $rc != 0 ] && [ $rc1 = 0 ] && grep -q "pid $P" "$D/double2.err" && same "$D/double" && r=ok || r=FAIL
row "second mss run into a live run's directory" "refused naming the pid; first run unharmed" "rc $rc: $(grep -o 'a live run writes there (macro pid [0-9]*)' "$D/double2.err" | head -1)" $r

# 6. A run into a finished run's directory: refused without --force, replaced with it.
"${RUN[@]}" --out "$D/ref" 2> "$D/again.err"; rc=$?
"$M" run "$C" --workers 0 --no-progress --out "$D/double" --force --set time.end=1 2> /dev/null; rc2=$?
n=$(ls "$D/double"/fluid_*.vtu | wc -l); listed=$(grep -c "<DataSet" "$D/double/fluid.pvd")
[ $rc != 0 ] && [ $rc2 = 0 ] && [ "$n" = "$listed" ] && r=ok || r=FAIL
row "mss run into a finished run's directory" "refused; --force empties it first" "rc $rc, then --force rc $rc2: $n frames, $listed listed" $r

# 7. The newest checkpoint corrupted (one byte), then resume: falls back to the older one.
"${RUN[@]}" --out "$D/corrupt" 2> "$D/corrupt.err" & P=$!
wait_step "$D/corrupt" 900; kill -INT $P; wait $P
NEW=$(ls -d "$D/corrupt/checkpoints"/step-* | sort | tail -1)
python3 -c "import sys;p=sys.argv[1];b=bytearray(open(p,'rb').read());b[-100]^=0x40;open(p,'wb').write(b)" "$NEW/micro-000000000.bin"
"$M" resume "$D/corrupt" --no-progress 2> "$D/corrupt-resume.err"; rc=$?
[ $rc = 0 ] && same "$D/corrupt" && grep -q "checksum mismatch" "$D/corrupt-resume.err" && r=ok || r=FAIL
row "SIGINT, newest checkpoint corrupted, resume" "refused checkpoint named, older one used, = ref" "rc $rc; $(grep -o 'checksum mismatch' "$D/corrupt-resume.err" | head -1); $( same "$D/corrupt" && echo identical || echo differ)" $r

# 8. An output frame deleted, then resume: refused, naming the file.
"${RUN[@]}" --out "$D/deleted" 2> "$D/deleted.err" & P=$!
wait_step "$D/deleted" 900; kill -INT $P; wait $P
rm "$D/deleted/fluid_00002.vtu"
"$M" resume "$D/deleted" --no-progress 2> "$D/deleted-resume.err"; rc=$?
[ $rc != 0 ] && grep -q "fluid_00002.vtu" "$D/deleted-resume.err" && r=ok || r=FAIL
row "SIGINT, a listed frame deleted, resume" "refused, naming the missing file" "rc $rc: $(grep -o 'fluid_00002.vtu[^:]*' "$D/deleted-resume.err" | head -1)" $r

# 9. No iceoryx2 data file of these runs is left in /dev/shm.
left=$(ls /dev/shm | grep '^mss_' | grep -v global_mgmt | wc -l)
[ "$left" = 0 ] && r=ok || r=FAIL
row "/dev/shm after all of the above" "no data files of the runs" "$left files (besides iceoryx2's management file)" $r

printf '| %-44s | %-44s | %-52s | %s |\n' "fault" "expected" "outcome" "result"
printf '|%s|%s|%s|%s|\n' "$(printf -- '-%.0s' {1..46})" "$(printf -- '-%.0s' {1..46})" "$(printf -- '-%.0s' {1..54})" "--------"
printf '%s\n' "${ROWS[@]}"
exit $FAIL
