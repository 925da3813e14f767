#!/usr/bin/env bash
# Instructions per controller tick on a Cortex-M4F: QEMU mps2-an386 runs footfall-qemu-count
# (the fixture replayed, policy only and learning) with -singlestep -d exec,nochain, so its
# execution log has one line per instruction; the instructions between the calls of
# footfall_marker around each tick are that tick's count (the method of DESIGN.md, "Cortex-M4F
# under QEMU"). Instruction counts, not cycles: the share of the period assumes a CPI.
#   bash firmware/qemu/count.sh            # prints the table (about half a minute)
#   CPI=1.5 MHZ=168 bash firmware/qemu/count.sh
#   PROFILE=1 bash firmware/qemu/count.sh  # instead: where the longest ticks' instructions go
set -euo pipefail
cd "$(dirname "$0")"
cpi=${CPI:-1.5}
mhz=${MHZ:-168}
target_dir=${CARGO_TARGET_DIR:-target}
cargo build --release --locked --quiet --bin footfall-qemu-count
elf=$target_dir/thumbv7em-none-eabihf/release/footfall-qemu-count

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
mkfifo "$tmp/exec.log"
# The log is ~1 GB of text: stream it through grep instead of writing it. A marker line ends in
# the function's symbol; the first line of each run of them is a call.
if [ "${PROFILE:-0}" = 1 ]; then
  # Instructions per function (the symbol QEMU prints for each), averaged over the spans of
  # more than 50,000 instructions (the learner's updates). Inlined code counts to its caller.
  awk '{ s = $NF }
    s == "footfall_marker" && prev != s { if (on && n > 50000) { spans++; all += n; for (k in c) tot[k] += c[k] }
                                          on = !on; delete c; n = 0 }
    on && s != "footfall_marker" { c[s]++; n++ }
    { prev = s }
    END { printf "%d spans over 50,000 instructions, mean %.0f; by function:\n", spans, all / spans
          for (k in tot) printf "%8.0f %s\n", tot[k] / spans, k }' <"$tmp/exec.log" >"$tmp/profile" &
else
  grep -n ' footfall_marker$' <"$tmp/exec.log" | cut -d: -f1 >"$tmp/marks" &
fi
grep_pid=$!
timeout 600 qemu-system-arm -cpu cortex-m4 -machine mps2-an386 -nographic \
  -semihosting-config enable=on,target=native -singlestep -d exec,nochain -D "$tmp/exec.log" \
  -kernel "$elf" >"$tmp/stdout"
wait "$grep_pid"
if [ "${PROFILE:-0}" = 1 ]; then
  head -1 "$tmp/profile"
  tail -n +2 "$tmp/profile" | sort -rn | head -20
  exit 0
fi

awk -v cpi="$cpi" -v mhz="$mhz" '
  FNR == NR { if ($1 != last + 1) call[++calls] = $1; last = $1; next }
  $1 == "kinds" { kinds[$2] = $3 }
  END {
    if (calls < 2 || calls % 2) { print "count.sh: odd number of marker calls: " calls > "/dev/stderr"; exit 1 }
    # Span k runs from call 2k-1 to call 2k; span 1 is empty: the markers themselves.
    overhead = call[2] - call[1]
    np = length(kinds["policy"]); nl = length(kinds["learner"])
    if ((calls / 2) - 1 != np + nl) { print "count.sh: " calls / 2 - 1 " spans for " np + nl " ticks" > "/dev/stderr"; exit 1 }
    for (i = 1; i <= np + nl; i++) {
      n = call[2 * i + 2] - call[2 * i + 1] - overhead
      if (i <= np) { c = "policy"; k = substr(kinds["policy"], i, 1) }
      else { c = "learner"; k = substr(kinds["learner"], i - np, 1) }
      if (k == "S") { sec[c]++; k = (c == "learner" && sec[c] > 1) ? "U" : "S" }
      key = c SUBSEP k
      cnt[key]++; sum[key] += n
      if (!(key in max) || n > max[key]) max[key] = n
      if (!(key in min) || n < min[key]) min[key] = n
    }
    period = mhz * 1000 / cpi
    printf "| tick (fixture: %d ticks, each replayed twice) | ticks | instructions min / mean / max | max, share of 1 ms at %d MHz, CPI %.2g | at CPI 1 |\n", np, mhz, cpi
    print "| --- | ---: | ---: | ---: | ---: |"
    split("policy -,policy T,policy S,policy E,learner -,learner T,learner S,learner U,learner E", rows, ",")
    names["policy -"] = "ordinary, policy only"
    names["policy T"] = "touchdown (oscillator reset), policy only"
    names["policy S"] = "Poincaré section, policy only"
    names["policy E"] = "fall (trial end), policy only"
    names["learner -"] = "ordinary, learner"
    names["learner T"] = "touchdown, learner"
    names["learner S"] = "section, learner, first of the trial (no update)"
    names["learner U"] = "section, learner, with map/value/policy updates"
    names["learner E"] = "fall (value update, trial end)"
    for (r = 1; r <= 9; r++) {
      split(rows[r], p, " "); key = p[1] SUBSEP p[2]
      if (!(key in cnt)) continue
      printf "| %s | %d | %d / %.0f / %d | %.1f %% | %.1f %% |\n", names[rows[r]], cnt[key], min[key], sum[key] / cnt[key], max[key], 100 * max[key] / period, 100 * max[key] / (mhz * 1000)
    }
    printf "\nmarker overhead subtracted: %d instructions a span\n", overhead
  }' "$tmp/marks" "$tmp/stdout"
