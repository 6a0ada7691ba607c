#!/usr/bin/env bash
# kill -9 at random moments of real (simulated) scans → recover → resume → process.
#
# For each kill: a `vinescan scan` of a small plan is started, SIGKILLed after a random
# delay (uniform over 0.3 s .. 90 % of an uninterrupted scan's time, measured first),
# its `.mcap.part` recovered with `vinescan recover`, the scan resumed from the
# recovered file with `vinescan scan --resume` to completion, and the parts processed
# as one with `vinescan process DIR` (every point of the plan must be processed, once).
# Per kill it prints the recordings taken before the kill (the engine's debug log),
# those on disk after recovery, those of complete points, and the losses:
#   lost      = taken − recovered        (handed to the recorder, never on disk)
#   re-taken  = taken − complete points × recordings per point (what the resume redid)
# Not part of `cargo test` (minutes). Usage, from the repository root:
#   tests/scripts/kill_resume.sh [KILLS] [--full] [extra scan flags...]
# (`--full`: the default plan of configs/sim.toml instead of the small one)
# with VINESCAN=path/to/vinescan (default: $CARGO_TARGET_DIR or target, release if
# built, else debug).
set -euo pipefail
kills=${1:-20}
shift || true
if [[ ${1:-} == --full ]]; then
    shift
    plan=("$@")
else
    plan=(--width-mm 100 --height-mm 50 "$@")
fi
target=${CARGO_TARGET_DIR:-target}
bin=${VINESCAN:-}
if [[ -z $bin ]]; then
    if [[ -x $target/release/vinescan ]]; then bin=$target/release/vinescan; else bin=$target/debug/vinescan; fi
fi
[[ -x $bin ]] || { echo "kill_resume: no vinescan binary at $bin (cargo build -p vinescan)" >&2; exit 2; }
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
scan() { "$bin" scan --config configs/sim.toml --no-zenoh "${plan[@]}" "$@"; }
json() { python3 -c "import json,sys; v=json.load(open(sys.argv[1])); print(eval(sys.argv[2]))" "$@"; }

t0=$(date +%s.%N)
scan --out "$work/ref" --json >"$work/ref.json" 2>/dev/null
t1=$(date +%s.%N)
full=$(python3 -c "print($t1 - $t0)")
points=$(json "$work/ref.json" 'v["points"]')
per_point=$(python3 -c "print($(json "$work/ref.json" 'v["recordings"]') // $points)")
echo "binary $bin; uninterrupted scan: $points points × $per_point recordings in ${full%.*} s"
printf '%4s %7s %6s %9s %6s %9s %5s %9s %8s %s\n' kill delay_s taken recovered lost complete pts re-taken resumed processed
ok=0; done_kills=0; attempts=0; lost_all=(); retaken_all=()
while ((done_kills < kills && attempts < 3 * kills)); do
    attempts=$((attempts + 1))
    d="$work/k$attempts"; mkdir -p "$d"
    delay=$(python3 -c "import random; print(round(random.uniform(0.3, 0.9 * $full), 2))")
    # The binary itself in the background (not through a function: a subshell's pid
    # would be killed, not vinescan's).
    VINESCAN_LOG="warn,vinescan::engine=debug" "$bin" scan --config configs/sim.toml --no-zenoh "${plan[@]}" \
        --out "$d/out" >/dev/null 2>"$d/log" &
    pid=$!
    sleep "$delay"
    if ! kill -9 "$pid" 2>/dev/null; then wait "$pid" || true; echo "  (scan ended before the kill at $delay s; again)"; continue; fi
    wait "$pid" 2>/dev/null || true
    part=$(ls "$d"/out/*.mcap.part 2>/dev/null | head -1 || true)
    if [[ -z $part ]]; then echo "  (no .part at $delay s; again)"; continue; fi
    done_kills=$((done_kills + 1))
    taken=$(grep -o 'recordings_taken=[0-9]*' "$d/log" | tail -1 | cut -d= -f2 || true); taken=${taken:-0}
    resumed=no; processed=no; recovered=-; complete=-; lost=-; retaken=-
    if "$bin" recover "$part" --json >"$d/recover.json" 2>"$d/recover.err"; then
        recovered=$(json "$d/recover.json" 'v["topics"].get("/acoustic", 0)')
        complete=$(json "$d/recover.json" 'v["points_complete"]')
        lost=$((taken - recovered)); retaken=$((taken - complete * per_point))
        file=$(json "$d/recover.json" 'v["output"]')
        if scan_out=$("$bin" scan --config configs/sim.toml --no-zenoh --resume "$file" --json 2>"$d/resume.err"); then
            resumed=yes
            if "$bin" process --json "$d/out" >"$d/process.json" 2>"$d/process.err" &&
                [[ $(json "$d/process.json" 'v["points_processed"] == '"$points"' and v["problems"] == []') == True ]]; then
                processed=yes; ok=$((ok + 1))
            fi
        elif grep -q "is complete" "$d/resume.err"; then
            # Killed after the last point's mark: nothing left to resume.
            resumed=complete
            if "$bin" process --json "$d/out" >"$d/process.json" 2>"$d/process.err" &&
                [[ $(json "$d/process.json" 'v["points_processed"] == '"$points") == True ]]; then
                processed=yes; ok=$((ok + 1))
            fi
        fi
    fi
    [[ $lost != - ]] && lost_all+=("$lost") && retaken_all+=("$retaken")
    printf '%4s %7s %6s %9s %6s %9s %5s %9s %8s %s\n' "$done_kills" "$delay" "$taken" "$recovered" "$lost" "$((complete * per_point))" "$complete" "$retaken" "$resumed" "$processed"
done
stats() { python3 -c "import sys,statistics as s; v=[int(x) for x in sys.argv[1:]] or [0]; print(f'min {min(v)}, median {s.median(v)}, max {max(v)}')" "$@"; }
echo "kill -9 at $done_kills random moments: $ok recovered valid and resumed to completion (process over the parts: all $points points, none twice)"
echo "recordings lost per kill (taken, never on disk): $(stats "${lost_all[@]}")"
echo "recordings re-taken per kill (lost + the partial point's): $(stats "${retaken_all[@]}")"
[[ $ok -eq $done_kills && $done_kills -eq $kills ]]
