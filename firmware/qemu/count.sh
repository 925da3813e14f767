#!/usr/bin/env bash
# Instructions per controller tick on a Cortex-M4F: QEMU mps2-an386 runs footfall-qemu-count
# (the fixture replayed, policy only and learning) with -singlestep -d exec,nochain, so its
# execution log has one line per instruction; the instructions between the calls of
# footfall_marker around each tick are that tick's count (the method of DESIGN.md, "Cortex-M4F
# under QEMU"). Instruction counts, not cycles: the share of the period assumes a CPI.
#   bash firmware/qemu/count.sh            # prints the table (about half a minute)
#   CPI=1.5 MHZ=168 bash firmware/qemu/count.sh
#   PROFILE=1 bash firmware/qemu/count.sh  # instead: where the longest ticks' instructions go
#   MODEL=1 bash firmware/qemu/count.sh    # instead: cycles from the instruction mix (below)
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
if [ "${MODEL:-0}" = 1 ]; then
  # Per span class (by length), how often each address ran and how often control left it for
  # another address than the next one (a taken branch).
  awk '{ s = $NF; split($4, f, "/"); pc = f[2] }
    s == "footfall_marker" && prev != s {
      if (on) { cl = n < 3000 ? "ordinary" : n < 50000 ? "section" : "learning"; spans[cl]++; len[cl] += n
                for (k in c) { tot[cl SUBSEP k] += c[k] }; for (k in t) { tak[cl SUBSEP k] += t[k] } }
      on = !on; delete c; delete t; n = 0; last = "" }
    on && s != "footfall_marker" { if (last != "") { d = hex(pc) - hex(last); if (d != 2 && d != 4) t[last]++ }
                                   c[pc]++; n++; last = pc }
    { prev = s }
    function hex(h,  i, v) { v = 0; for (i = 1; i <= length(h); i++) v = v * 16 + index("0123456789abcdef", substr(h, i, 1)) - 1; return v }
    END { for (k in tot) { split(k, kk, SUBSEP); print "C", kk[1], kk[2], tot[k] / spans[kk[1]], (k in tak ? tak[k] : 0) / spans[kk[1]] }
          for (cl in spans) print "S", cl, spans[cl], len[cl] / spans[cl] }' <"$tmp/exec.log" >"$tmp/model" &
elif [ "${PROFILE:-0}" = 1 ]; then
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
if [ "${MODEL:-0}" = 1 ]; then
  # Cortex-M4 cycle timings (TRM, "Processor instruction timings", and the FPU's): most ALU, MUL
  # and FPU data instructions 1; loads and stores 2 (LDRD/STRD 3, LDM/STM/PUSH/POP and VLDM/VSTM
  # 1 + registers); a taken branch 3 (1 + a pipeline refill of 2); VMLA/VMLS/VFMA 3; VDIV/VSQRT 14;
  # SDIV/UDIV 7 (2–12). Flash wait states are taken as hidden by the ART accelerator.
  { llvm-objdump -d --no-show-raw-insn "$elf" 2>/dev/null || arm-none-eabi-objdump -d "$elf"; } |
    awk -F'\t' '/^ *[0-9a-f]+:/ { a = $1; gsub(/[ :]/, "", a); while (length(a) < 8) a = "0" a; print "I", a, $2, $3 }' >"$tmp/insns"
  awk -v mhz="$mhz" '
    $1 == "I" { m[$2] = $3; ops[$2] = $0; next }
    $1 == "S" { spans[$2] = $3; len[$2] = $4; next }
    $1 == "C" { n = $4; tk = $5; op = m[$3]; base = op; sub(/\..*/, "", base)
      regs = 0; if (ops[$3] ~ /\{/) { r = ops[$3]; sub(/.*\{/, "", r); sub(/\}.*/, "", r); regs = split(r, rr, ",") }
      if (base ~ /^(vdiv|vsqrt)/) c = 14
      else if (base ~ /^(sdiv|udiv)/) c = 7
      else if (base ~ /^(vmla|vmls|vnmla|vnmls|vfma|vfms|vfnma|vfnms)/) c = 3
      else if (base ~ /^(push|pop|ldm|stm|vpush|vpop|vldm|vstm)/) c = 1 + regs
      else if (base ~ /^(ldrd|strd)/) c = 3
      else if (base ~ /^(ldr|str|vldr|vstr)/) c = 2
      else c = 1
      cyc[$2] += n * c + tk * 2; cnt[$2] += n; bym[$2 SUBSEP base] += n * c + tk * 2 }
    END { printf "| span class (by length) | spans | instructions (mean) | cycles, modelled (mean) | CPI | share of 1 ms at %d MHz |\n| --- | ---: | ---: | ---: | ---: | ---: |\n", mhz
          split("ordinary,section,learning", cls, ",")
          for (i = 1; i <= 3; i++) { cl = cls[i]; if (!(cl in spans)) continue
            printf "| %s | %d | %.0f | %.0f | %.2f | %.1f %% |\n", cl, spans[cl], len[cl], cyc[cl] / 1, cyc[cl] / cnt[cl], 100 * cyc[cl] / (mhz * 1000) }
          for (k in bym) { split(k, kk, SUBSEP); if (kk[1] == "learning") printf "%8.0f %s\n", bym[k], kk[2] > bymfile } }' \
    bymfile="$tmp/bym" "$tmp/insns" "$tmp/model"
  if [ -s "$tmp/bym" ]; then
    echo; echo "learning spans, modelled cycles by instruction (top 10):"
    sort -rn "$tmp/bym" | head -10
  fi
  exit 0
fi
if [ "${PROFILE:-0}" = 1 ]; then
  head -1 "$tmp/profile"
  tail -n +2 "$tmp/profile" | sort -rn | head -20
  exit 0
fi

awk -v cpi="$cpi" -v mhz="$mhz" '
  FNR == NR { if ($1 != last + 1) call[++calls] = $1; last = $1; next }
  $1 == "kinds" { kinds[$2] = $3 }
  $1 == "stack" { stack[$2] = $3 }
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
    printf "stack below the replay loop (deepest of all ticks, by painting): policy only %d B, learner %d B\n", stack["policy"], stack["learner"]
  }' "$tmp/marks" "$tmp/stdout"
