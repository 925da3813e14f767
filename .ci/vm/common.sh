# Sourced by the scripts in .ci/vm/: where the VM lives and how the scripts talk.
# shellcheck shell=bash

vm_here=$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)
vm_repo=$(cd "$vm_here/../.." && pwd)

# The cache of kernel, modules and initramfs. target/ is git-ignored and survives between runs.
VM_DIR=${FOOTFALL_VM_DIR:-$vm_repo/target/vm}

vm_log() { printf '%s: %s\n' "${0##*/}" "$*" >&2; }
vm_die() { vm_log "error: $*"; exit 1; }

# Seconds since the epoch with milliseconds, for timing without external tools.
vm_now() { local t=$EPOCHREALTIME; printf '%s' "${t%???}"; }
vm_elapsed() { awk -v a="$1" -v b="$(vm_now)" 'BEGIN { printf "%.2f", b - a }'; }

# How the vcan test binaries are built (FOOTFALL_HIL_LINK):
#   dynamic (default): for the host, like the test stage, so after `cargo test --workspace` only
#     the workspace crates are rebuilt for the vcan features (measured: 47 s of CPU, against ~8 min
#     for a static build, which shares nothing with the test stage); run-in-vm.sh copies the
#     host's loader and C library into the guest.
#   static: for the explicit target $vm_target with crt-static (the recipe of docs/architecture.md, "vcan in CI"), so the guest
#     needs no C library; the explicit target keeps crt-static away from build scripts and
#     proc-macros; line tables only make compiling, the guest's 9p reads and backtraces under TCG
#     cheaper.
vm_target=x86_64-unknown-linux-gnu

# cargo test through run-vcan.sh:  vm_cargo_test ARGS...  (e.g. "${vm_sel_base[@]}" --test T)
vm_cargo_test() {
	local runner=CARGO_TARGET_${vm_target^^}_RUNNER
	runner=${runner//-/_}
	case "${FOOTFALL_HIL_LINK:=dynamic}" in
	dynamic)
		env "$runner=$vm_here/run-vcan.sh" cargo test --locked "$@"
		;;
	static)
		env "$runner=$vm_here/run-vcan.sh" \
			CARGO_PROFILE_TEST_DEBUG="${CARGO_PROFILE_TEST_DEBUG:-line-tables-only}" \
			RUSTFLAGS="${RUSTFLAGS:+$RUSTFLAGS }-C target-feature=+crt-static" \
			cargo test --locked --target "$vm_target" "$@"
		;;
	*) vm_die "FOOTFALL_HIL_LINK must be dynamic or static, not '$FOOTFALL_HIL_LINK'" ;;
	esac
}

# cargo build of the workspace's programs with the same features, profile and target as
# vm_cargo_test, so that they land beside the test binaries (target/<profile>/, found by
# tests/tests/hil_programs.rs):  vm_cargo_build_bins ARGS...  (e.g. "${vm_sel_base[@]}")
vm_cargo_build_bins() {
	case "${FOOTFALL_HIL_LINK:=dynamic}" in
	dynamic)
		cargo build --locked --profile test --bins "$@"
		;;
	static)
		CARGO_PROFILE_TEST_DEBUG="${CARGO_PROFILE_TEST_DEBUG:-line-tables-only}" \
			RUSTFLAGS="${RUSTFLAGS:+$RUSTFLAGS }-C target-feature=+crt-static" \
			cargo build --locked --profile test --target "$vm_target" --bins "$@"
		;;
	*) vm_die "FOOTFALL_HIL_LINK must be dynamic or static, not '$FOOTFALL_HIL_LINK'" ;;
	esac
}

# Reads cargo's --message-format=json on stdin; prints "TARGET-NAME<TAB>EXECUTABLE" per test binary.
vm_executables() {
	python3 -c '
import json, sys
for line in sys.stdin:
    try:
        m = json.loads(line)
    except ValueError:
        continue
    if m.get("reason") == "compiler-artifact" and m.get("executable") and m["profile"]["test"]:
        print(m["target"]["name"] + "\t" + m["executable"])
'
}

# The vcan tests of the workspace: each test target of a package that declares a feature named in
# FOOTFALL_HIL_FEATURES (default "vcan vcan_tests") and is gated on it, by required-features in
# Cargo.toml or by a crate-level #![cfg(... feature = "F" ...)] in its source. Sets
#   vm_sel_list: lines "PACKAGE FEATURE TARGET"
#   vm_sel_base: --workspace --features P/F,...  (one feature set for all: one build, no churn)
#   vm_sel_tests: --test T ...
vm_select() {
	vm_sel_list=$(cd "$vm_repo" && cargo metadata --locked --no-deps --format-version 1 |
		FEATURES="${FOOTFALL_HIL_FEATURES:-vcan vcan_tests}" python3 -c '
import json, os, re, sys
features = os.environ["FEATURES"].split()
for p in json.load(sys.stdin)["packages"]:
    declared = [f for f in features if f in p["features"]]
    for t in p["targets"]:
        if "test" not in t["kind"]:
            continue
        hil = [f for f in t.get("required-features", []) if f in declared]
        if not hil:
            with open(t["src_path"], encoding="utf-8") as src:
                gates = " ".join(re.findall(r"^#!\[cfg\((.*)\)\]", src.read(), re.M))
            hil = [f for f in declared if f"feature = \"{f}\"" in gates]
        if hil:
            print(p["name"], hil[0], t["name"])
') || vm_die "cargo metadata failed"
	[ -n "$vm_sel_list" ] || vm_die "no test target is gated on any of: ${FOOTFALL_HIL_FEATURES:-vcan vcan_tests}"
	local pkg feature name features=
	vm_sel_tests=()
	while read -r pkg feature name; do
		case ",$features," in *",$pkg/$feature,"*) ;; *) features=${features:+$features,}$pkg/$feature ;; esac
		vm_sel_tests+=(--test "$name")
	done <<<"$vm_sel_list"
	vm_sel_base=(--workspace --features "$features")
}
