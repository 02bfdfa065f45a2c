#!/usr/bin/env bash
# Before/after report of issue 9: runs both bad-input tables (tests/bad_input.rs,
# tests/bad_input_bench.rs) against an old build and against this tree's build, runs the other
# tests that cover the issue's items against the old build or tree, and writes docs/BAD_INPUT.md.
#
#   tests/bad_input_before_after.sh OLD_TREE [PREV_BIN]
#
# OLD_TREE is a checkout of the state before the issue-9 work with its binary built, e.g.
#   git worktree add --detach ../wt9old 913e15f
#   mkdir -p ../wt9old/target && cp -a target/debug ../wt9old/target/   # dependencies only
#   (cd ../wt9old && cargo build --bin landing-gear)
# The tables' fixtures and simulated buses always come from this tree; only the binary is old.
# PREV_BIN, optional, is a binary built just before the fixes that came after the issue-9 work
# (`land --note` without `--record`, `sweep --vary` errors: `sweep` did not exist at OLD_TREE);
# bad_input.rs is run against it as well, for those items.
set -euo pipefail
cd "$(dirname "$0")/.."

OLD_TREE=$(cd "${1:?usage: $0 OLD_TREE (a built checkout of the pre-fix state)}" && pwd)
OLD_BIN="$OLD_TREE/target/debug/landing-gear"
PREV_BIN="${2:-}"
NEW_BIN="$PWD/target/debug/landing-gear"
[ -x "$OLD_BIN" ] || { echo "$OLD_BIN: not built" >&2; exit 2; }
OLD_REV=$(git -C "$OLD_TREE" rev-parse --short HEAD)
NEW_REV=$(git rev-parse --short HEAD)
# The report being rewritten does not count as a change.
[ -z "$(git status --porcelain -- . ':!docs/BAD_INPUT.md')" ] ||
    NEW_REV="$NEW_REV with uncommitted changes"
WORK=$(mktemp -d)
trap 'rm -rf "$WORK"' EXIT

# Builds the binary and the test crates first: the "now" runs use this tree's binary.
cargo test --no-run --test bad_input --test bad_input_bench --test signals_cli --test ci_rules \
    >/dev/null 2>&1

tables() { # $1 binary, $2 TSV file
    LG_BAD_INPUT_BIN="$1" LG_BAD_INPUT_TSV="$2" \
        cargo test --test bad_input --test bad_input_bench -- --nocapture 2>/dev/null \
        | grep -E '^(bad_input|  )' | grep -v $'\t' || true
}
echo "== tables against $OLD_BIN ($OLD_REV)"
tables "$OLD_BIN" "$WORK/before.tsv"
: >"$WORK/prev.tsv"
if [ -n "$PREV_BIN" ]; then
    echo "== bad_input against $PREV_BIN"
    LG_BAD_INPUT_BIN="$PREV_BIN" LG_BAD_INPUT_TSV="$WORK/prev.tsv" \
        cargo test --test bad_input -- --nocapture 2>/dev/null \
        | grep -E '^(bad_input|  )' | grep -v $'\t' || true
fi
echo "== tables against $NEW_BIN ($NEW_REV)"
tables "$NEW_BIN" "$WORK/after.tsv"

# Other tests: name, env for "before", env for "now". Each run under a time limit.
other() { # $1 test crate, $2 test name, $3 "before" env assignment, $4 "now" env assignment
    local b n
    if env "$3" RUST_BACKTRACE=0 timeout 180 cargo test -q --test "$1" "$2" -- --exact \
        >"$WORK/out" 2>&1; then b=pass; else b=FAIL; fi
    if env "$4" RUST_BACKTRACE=0 timeout 180 cargo test -q --test "$1" "$2" -- --exact \
        >"$WORK/out" 2>&1; then n=pass; else n=FAIL; fi
    printf '%s::%s\t%s\t%s\n' "$1" "$2" "$b" "$n" | tee -a "$WORK/other.tsv"
}
echo "== other tests (before, now)"
: >"$WORK/other.tsv"
for t in a_time_scale_the_plant_cannot_follow_is_refused \
    sigterm_ends_sim_at_the_largest_time_scale_within_a_second \
    monitor_keeps_a_sigint_that_arrives_during_bus_reads; do
    other signals_cli "$t" "LG_BAD_INPUT_BIN=$OLD_BIN" "LG_BAD_INPUT_BIN=$NEW_BIN"
done
for t in ci_gates_formatting_and_clippy_with_warnings_denied \
    the_workspace_denies_unwrap_expect_and_print_stdout \
    tests_that_need_an_external_tool_skip_through_the_one_helper; do
    other ci_rules "$t" "LG_TREE=$OLD_TREE" "LG_TREE=$PWD"
done

python3 tests/bad_input_report.py "$WORK/before.tsv" "$WORK/after.tsv" "$WORK/other.tsv" \
    "$OLD_REV" "$NEW_REV" "$WORK/prev.tsv" "${PREV_BIN:+$(basename "$PREV_BIN")}" >docs/BAD_INPUT.md
echo "wrote docs/BAD_INPUT.md"
