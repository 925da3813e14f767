#!/usr/bin/env bash
# The fuzz stage of CI: every cargo-fuzz target of hal/fuzz, firmware/fuzz and host-sim/fuzz for
# FOOTFALL_FUZZ_SECONDS each (60), from the corpus kept in the repo (<crate>/corpus/<target>,
# read only; what the run finds goes to target/fuzz-corpus/), on the nightly toolchain it
# installs with cargo-fuzz, all three crates building into one target directory (target/fuzz);
# then the exhaustive blob test (every single-byte change of the board's policy blob) in the
# test profile, on the test stage's build (a release build of the workspace would cost another
# gigabyte of disk for 10 % less time). Prints each target's executions; a crash fails the stage and
# leaves its input in <crate>/artifacts/<target>/.
#   bash .ci/fuzz.sh
set -euo pipefail
cd "$(dirname "$0")/.."
root=$PWD
secs=${FOOTFALL_FUZZ_SECONDS:-60}
# cargo-fuzz builds with the address sanitizer, which needs nightly.
cargo_fuzz_version=0.13.2

rustup toolchain install nightly --profile minimal >/dev/null
if ! cargo fuzz --version 2>/dev/null | grep -q "$cargo_fuzz_version"; then
	cargo install cargo-fuzz --version "$cargo_fuzz_version" --locked
fi

summary=()
for crate in hal/fuzz firmware/fuzz host-sim/fuzz; do
	for target in $(cd "$crate" && cargo +nightly fuzz list); do
		found=$root/target/fuzz-corpus/$crate/$target
		mkdir -p "$found" "$root/$crate/corpus/$target"
		log=$root/target/fuzz-corpus/$crate/$target.log
		echo "fuzz: $crate $target, $secs s"
		rc=0
		(cd "$crate" && cargo +nightly fuzz run --target-dir "$root/target/fuzz" "$target" "$found" "corpus/$target" -- \
			-max_total_time="$secs" -print_final_stats=1) >"$log" 2>&1 || rc=$?
		# libFuzzer's final line: "Done N runs in S second(s)"; its stats: stat::number_of_executed_units.
		runs=$(sed -n 's/^stat::number_of_executed_units: *//p' "$log" | tail -1)
		if [ "$rc" -ne 0 ]; then
			tail -40 "$log"
			echo "fuzz: $crate $target FAILED (exit $rc); the input is in $crate/artifacts/$target/"
			exit 1
		fi
		summary+=("$(printf '%-16s %-14s %12s executions in %s s, corpus %s files' \
			"$crate" "$target" "${runs:-?}" "$secs" "$(ls "$found" | wc -l)")")
	done
done

echo "fuzz: the exhaustive blob test (every single-byte change of the board's policy)"
cargo test --locked -p footfall-tests --test blob_exhaustive -- --ignored --nocapture

echo
echo "fuzz: executions (no crash)"
printf '  %s\n' "${summary[@]}"
