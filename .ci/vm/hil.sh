#!/usr/bin/env bash
# The HIL stage of CI: every test target of the workspace that requires the feature `vcan` or
# `vcan_tests` (the names in $FOOTFALL_HIL_FEATURES), built static and run where vcan0 and vcan1 exist: directly
# on a host whose kernel has vcan, else one QEMU VM boot per test binary (this machine, CI).
#   bash .ci/vm/hil.sh
# Steps: VM setup (cached in target/vm/), selftest.sh (a failing guest test must fail the run),
# then cargo test of the discovered targets with run-vcan.sh as the runner. Fails if any fails.
# A new vcan test needs only its [[test]] entry with required-features = ["vcan"].
set -euo pipefail
# shellcheck source=common.sh
. "$(dirname "${BASH_SOURCE[0]}")/common.sh"
cd "$vm_repo"

started=$(vm_now)
timings=()
phase() { timings+=("$(printf '%-34s %7s s' "$1" "$(vm_elapsed "$2")")"); }

mode=$("$vm_here/run-vcan.sh" --mode)
echo "hil: vcan tests run on the $mode"
if [ "$mode" = vm ]; then
	t=$(vm_now)
	"$vm_here/setup.sh" >/dev/null
	phase "VM setup" "$t"
fi

# The targets: "PACKAGE FEATURE TARGET" for each test target that requires a HIL feature, either in
# Cargo.toml (required-features) or by a crate-level #![cfg(... feature = "F" ...)] in its source.
t=$(vm_now)
targets=$(cargo metadata --locked --no-deps --format-version 1 |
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
')
phase "discover test targets" "$t"
[ -n "$targets" ] || vm_die "no test target requires any of: ${FOOTFALL_HIL_FEATURES:-vcan vcan_tests}"
echo "hil: test targets:"
sed 's/^/  /' <<<"$targets"

t=$(vm_now)
"$vm_here/selftest.sh"
phase "selftest (build + checks)" "$t"

# One cargo test per package and feature, every target of it in one go; --no-fail-fast so one
# failing binary does not hide the others.
failed=()
while read -r pkg feature; do
	args=()
	while read -r _ _ name; do args+=(--test "$name"); done < <(awk -v p="$pkg" -v f="$feature" '$1 == p && $2 == f' <<<"$targets")
	t=$(vm_now)
	vm_cargo_test -p "$pkg" --features "$feature" "${args[@]}" --no-run
	phase "build $pkg ($feature)" "$t"
	t=$(vm_now)
	vm_cargo_test -p "$pkg" --features "$feature" "${args[@]}" --no-fail-fast || failed+=("$pkg ($feature)")
	phase "run $pkg ($feature), $((${#args[@]} / 2)) binaries" "$t"
done < <(awk '{ print $1, $2 }' <<<"$targets" | sort -u)

phase "HIL stage total" "$started"
echo
echo "hil: timing ($mode)"
printf '  %s\n' "${timings[@]}"
if [ ${#failed[@]} -gt 0 ]; then
	echo "hil: FAILED: ${failed[*]}"
	exit 1
fi
echo "hil: all vcan tests passed"
