#!/usr/bin/env bash
# Instructions and modelled cycles per controller tick on a Cortex-M4F (MACHINE=an386, the
# default) or a Cortex-M7 (MACHINE=an500: the `an500` build, its learner's map sparse).
#
# QEMU mps2-an386 (or mps2-an500) runs footfall-qemu-count (loading the board's default policy, then the fixture log replayed
# three times: the policy-only controller, the learning controller, and the policy-only
# controller behind the bus client as the board runs it) with -singlestep -d exec,nochain, so that its execution log has one line per
# instruction; the instructions between the calls of footfall_marker around each tick are that
# tick's count (the method of docs/architecture.md, "The Cortex-M4F under QEMU"). The log is ~1 GB of text: it
# is streamed through awk, never written.
#
# QEMU counts no cycles. Each executed instruction is also costed with the Cortex-M4's timings
# (TRM "Processor instruction timings" and the FPU's): ALU, MUL and most FPU data instructions 1;
# LDR/STR/VLDR/VSTR 2; LDRD/STRD 3; LDM/STM/PUSH/POP/VLDM/VSTM/VPUSH/VPOP 1 + registers;
# VMLA/VMLS/VFMA 3; VDIV/VSQRT 14; SDIV/UDIV 7 (2–12); +2 for a taken branch (a pipeline refill);
# flash wait states taken as hidden by the ART accelerator. A model, not a measurement.
# ARM publishes no instruction timings for the Cortex-M7 (its TRM has no such table), so on the
# an500 the same M4 model is applied: it assumes each instruction costs the M7 no more cycles
# than the M4, and gives nothing for the M7's superscalar pipeline (two instructions a cycle at
# best, CPI 0.5) or against its cache misses (code and data taken as in TCM or cache). CPI 1 is
# then one instruction a cycle, and half of it the floor.
#   bash firmware/qemu/count.sh            # the table (one to two minutes)
#   MHZ=180 bash firmware/qemu/count.sh    # another core clock
#   MACHINE=an500 bash firmware/qemu/count.sh  # the Cortex-M7 (mps2-an500), MHZ 480 by default
#   PROFILE=1 bash firmware/qemu/count.sh  # instead: where the longest ticks' time goes
#   PROFILE=1 SPAN_MIN=25000 SPAN_MAX=30000 bash firmware/qemu/count.sh  # ... of ticks that long
#   TIMEOUT_S=1800 bash firmware/qemu/count.sh  # on a loaded machine (QEMU single-steps: slow)
set -euo pipefail
cd "$(dirname "$0")"
target_dir=${CARGO_TARGET_DIR:-target}
case "${MACHINE:-an386}" in
  an386) cpu=cortex-m4; mhz=${MHZ:-168}; features=() ;;
  # Its own target directory: the feature changes the ELF, which lies at the same path.
  an500) cpu=cortex-m7; mhz=${MHZ:-480}; features=(--features an500); target_dir=$target_dir/an500 ;;
  *) echo "count.sh: MACHINE is an386 or an500, not '$MACHINE'" >&2; exit 2 ;;
esac
machine=mps2-${MACHINE:-an386}
CARGO_TARGET_DIR=$target_dir cargo build --release --locked --quiet "${features[@]}" --bin footfall-qemu-count
elf=$target_dir/thumbv7em-none-eabihf/release/footfall-qemu-count

tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

# Each instruction's address (as QEMU prints it: 8 hex digits), the address after it, its
# mnemonic and its cycles.
{ llvm-objdump -d --no-show-raw-insn "$elf" 2>/dev/null || arm-none-eabi-objdump -d "$elf"; } |
  awk -F'\t' '/^ *[0-9a-f]+:/ {
      a = $1; gsub(/[ :]/, "", a); while (length(a) < 8) a = "0" a
      op = $2; base = op; sub(/\..*/, "", base)
      regs = 0; if ($3 ~ /\{/) { r = $3; sub(/.*\{/, "", r); sub(/\}.*/, "", r); regs = split(r, rr, ",") }
      if (base ~ /^(vdiv|vsqrt)/) c = 14
      else if (base ~ /^(sdiv|udiv)/) c = 7
      else if (base ~ /^(vmla|vmls|vnmla|vnmls|vfma|vfms|vfnma|vfnms)/) c = 3
      else if (base ~ /^(push|pop|ldm|stm|vpush|vpop|vldm|vstm)/) c = 1 + regs
      else if (base ~ /^(ldrd|strd)/) c = 3
      else if (base ~ /^(ldr|str|vldr|vstr)/) c = 2
      else c = 1
      if (prev != "") print prev, a, pm, pc_
      prev = a; pm = base; pc_ = c }
    END { print prev, "-", pm, pc_ }' >"$tmp/cost"

mkfifo "$tmp/exec.log"
# Per marked span: instructions, modelled cycles; and, over the spans of SPAN_MIN to SPAN_MAX
# instructions (default: the longest, the policy blob's load excluded), cycles by mnemonic and
# instructions by function.
awk -v profile="${PROFILE:-0}" -v lo="${SPAN_MIN:-20000}" -v hi="${SPAN_MAX:-100000}" '
  FNR == NR { next_of[$1] = $2; mn[$1] = $3; cost[$1] = $4; next }
  { split($4, f, "/"); pc = f[2]; s = $NF }
  s == "footfall_marker" && prev != s {
    if (on) {
      print "span", n, cyc
      if (n >= lo && n <= hi) { big++; for (k in bm) bym[k] += bm[k]; for (k in bf) byf[k] += bf[k] }
    }
    on = !on; n = 0; cyc = 0; last = ""; delete bm; delete bf
  }
  on && s != "footfall_marker" {
    c = cost[pc] + (last != "" && next_of[last] != pc ? 2 : 0)
    n++; cyc += c; last = pc
    if (profile == 1) { bm[mn[pc]] += c; bf[s]++ }
  }
  { prev = s }
  END { if (profile == 1 && big) {
          for (k in bym) printf "cycles %.0f %s\n", bym[k] / big, k
          for (k in byf) printf "insns %.0f %s\n", byf[k] / big, k } }' \
  "$tmp/cost" "$tmp/exec.log" >"$tmp/spans" &
awk_pid=$!
timeout "${TIMEOUT_S:-600}" qemu-system-arm -cpu "$cpu" -machine "$machine" -nographic \
  -semihosting-config enable=on,target=native -singlestep -d exec,nochain -D "$tmp/exec.log" \
  -kernel "$elf" >"$tmp/stdout"
wait "$awk_pid"

if [ "${PROFILE:-0}" = 1 ]; then
  echo "ticks of ${SPAN_MIN:-20000} to ${SPAN_MAX:-100000} instructions, mean modelled cycles by instruction:"
  awk '$1 == "cycles" { print $2, $3 }' "$tmp/spans" | sort -rn | head -12
  echo "and mean instructions by function (code inlined into a function counts to it):"
  awk '$1 == "insns" { print $2, $3 }' "$tmp/spans" | sort -rn | head -12
  exit 0
fi

awk -v mhz="$mhz" '
  FNR == NR { if ($1 == "span") { ++spans; ins[spans] = $2; cyc[spans] = $3 } next }
  $1 == "kinds" { kinds[$2] = $3 }
  $1 == "stack" { stack[$2] = $3 }
  END {
    # Span 1 is an empty pair of calls: the markers themselves, subtracted from every span.
    # Then the ticks of each case, in the order the target ran them.
    oi = ins[1]; oc = cyc[1]
    ncases = split("load policy learner board rx", cases, " ")
    total = 0
    for (j = 1; j <= ncases; j++) total += length(kinds[cases[j]])
    if (spans - 1 != total) { print "count.sh: " spans - 1 " spans for " total " ticks" > "/dev/stderr"; exit 1 }
    span = 1
    for (j = 1; j <= ncases; j++) {
      c = cases[j]; ks = kinds[c]
      for (i = 1; i <= length(ks); i++) {
        span++
        n = ins[span] - oi; y = cyc[span] - oc
        k = substr(ks, i, 1)
        if (k == "S") { sec[c]++; k = (c == "learner" && sec[c] > 1) ? "U" : "S" }
        key = c SUBSEP k
        cnt[key]++; sum[key] += n; csum[key] += y
        if (!(key in max) || n > max[key]) max[key] = n
        if (!(key in cmax) || y > cmax[key]) cmax[key] = y
      }
    }
    period = mhz * 1000
    printf "| tick (fixture: %d ticks, replayed in each case) | ticks | instructions mean / max | modelled cycles max (CPI) | share of 1 ms at %d MHz | at CPI 1 |\n", length(kinds["policy"]), mhz
    print "| --- | ---: | ---: | ---: | ---: | ---: |"
    nrows = split("load L,policy -,policy T,policy S,policy E,learner -,learner W,learner T,learner S,learner U,learner E,board -,board T,board S,board E,board x,rx R,rx P", rows, ",")
    names["load L"] = "loading a policy blob (19.6 kB: params::decode checks, then writes)"
    names["policy -"] = "ordinary, policy only"
    names["policy T"] = "touchdown (oscillator reset), policy only"
    names["policy S"] = "Poincaré section, policy only"
    names["policy E"] = "fall (trial end), policy only"
    names["learner -"] = "ordinary, learner"
    names["learner W"] = "ordinary + a slice of deferred learning updates"
    names["learner T"] = "touchdown, learner"
    names["learner S"] = "section, learner, first of the trial (no update)"
    names["learner U"] = "section, learner, a transition observed (its updates queued)"
    names["learner E"] = "fall, learner (value update, trial end)"
    names["board -"] = "board tick (bus poll + read + tick + command), ordinary"
    names["board T"] = "board tick, touchdown"
    names["board S"] = "board tick, Poincaré section"
    names["board E"] = "board tick, fall"
    names["board x"] = "board tick, a read refused"
    names["rx R"] = "board RX interrupt, one frame queued with its stamp (hal::rx; the bxCAN register reads not counted)"
    names["rx P"] = "board tick, one frame taken from the queue, its stamp turned into µs"
    for (r = 1; r <= nrows; r++) {
      split(rows[r], p, " "); key = p[1] SUBSEP p[2]
      if (!(key in cnt)) continue
      printf "| %s | %d | %.0f / %d | %d (%.2f) | %.1f %% | %.1f %% |\n", names[rows[r]], cnt[key], sum[key] / cnt[key], max[key], cmax[key], csum[key] / sum[key], 100 * cmax[key] / period, 100 * max[key] / period
    }
    printf "\nmarker overhead subtracted: %d instructions, %d cycles a span\n", oi, oc
    printf "stack below the replay loop (deepest of all ticks, by painting): policy only %d B, learner %d B, board tick %d B\n", stack["policy"], stack["learner"], stack["board"]
  }' "$tmp/spans" "$tmp/stdout"
