"""Writes docs/BAD_INPUT.md (to stdout) from the runs of tests/bad_input_before_after.sh.

Arguments: before.tsv after.tsv other.tsv OLD_REV NEW_REV [prev.tsv PREV_NAME]. The TSV rows are those the
bad-input runner writes (tests/bad_input_support); other.tsv has `test<TAB>before<TAB>now`.
"""

import sys
from collections import OrderedDict

COLS = ["table", "index", "sub", "case", "expected", "seen", "msg", "panic", "hang", "result", "why"]


def load(path):
    rows = OrderedDict()
    with open(path, encoding="utf-8") as f:
        for line in f:
            parts = line.rstrip("\n").split("\t")
            if len(parts) != len(COLS):
                continue
            r = dict(zip(COLS, parts))
            rows[(r["table"], int(r["index"]))] = r
    return rows


before, after = load(sys.argv[1]), load(sys.argv[2])
other = {}
with open(sys.argv[3], encoding="utf-8") as f:
    for line in f:
        name, b, n = line.rstrip("\n").split("\t")
        other[name] = (b, n)
old_rev, new_rev = sys.argv[4], sys.argv[5]
prev = load(sys.argv[6]) if len(sys.argv) > 7 and sys.argv[7] else {}
prev_name = sys.argv[7] if prev else ""

# The items: (item, table cases as (table, case name), other tests by name).
B, BB = "bad_input", "bad_input_bench"
ITEMS = [
    ("`plot --width 100000 --height 100000` panics; 38000 x 38000 takes 4.3 GB",
     [(B, "plot {dir}/good.mcap -o {dir}/x.png --width 100000 --height 100000"),
      (B, "plot {dir}/good.mcap -o {dir}/x.png --width 38000 --height 38000")], []),
    ("`sim --realtime --time-scale 1e8 --duration 2` spins and ignores SIGTERM",
     [(B, "sim --realtime --time-scale 1e8 --duration 2")],
     ["signals_cli::a_time_scale_the_plant_cannot_follow_is_refused",
      "signals_cli::sigterm_ends_sim_at_the_largest_time_scale_within_a_second"]),
    ("`monitor` loses a Ctrl-C that arrives during bus reads", [],
     ["signals_cli::monitor_keeps_a_sigint_that_arrives_during_bus_reads"]),
    ("echoing adapter: `scan` reports \"found 254 servos\", `ping 200` answers; no echo-cancel option",
     [(BB, "scan --port {echo} --ids 0-20"), (BB, "ping --port {echo} 200"),
      (BB, "scan --port {echo} --ids 1-8 --echo-cancel"), (BB, "ping --port {echo} --echo-cancel 200")], []),
    ("echoing adapter: the start-up error blames \"angle limit\"",
     [(BB, "land --scenario flat --faults echo"), (BB, "read --port {echo} 1 cw_angle_limit")], []),
    ("5 % byte-drop bus: `scan` misses 1-2 servos and exits 0",
     [(BB, "scan --port {lossy} --ids 1-8"), (BB, "scan --port {bus} --ids 1-10")], []),
    ("`write 1 cw_angle_limit 1000` while CCW is 963 is written (inverted limits)",
     [(BB, "write --port {bus} 1 cw_angle_limit 1000"), (BB, "write --port {bus} 1 ccw_angle_limit 600")], []),
    ("the Goal Position / limit check uses the servo's EEPROM limits, never `--config`'s",
     [(BB, "write --port {bus} --config {dir}/narrow.toml 1 cw_angle_limit 640"),
      (BB, "write --port {bus} --config {dir}/narrow.toml 1 ccw_angle_limit 950"),
      (BB, "write --port {bus} --config {dir}/narrow.toml 1 goal_position 950")], []),
    ("`info` exits 0 on random bytes, says \"complete\" for a file missing its last 10 bytes",
     [(B, "info {dir}/random.mcap"), (B, "info {dir}/cut10.mcap")], []),
    ("`plot`, `export`, `replay` on a truncated file exit 0 with no warning",
     [(B, "plot {dir}/half.mcap -o {dir}/half.png"), (B, "export {dir}/half.mcap -o {dir}/h.csv"),
      (B, "replay {dir}/land_half.mcap --controller")], []),
    ("`recover` of an empty file says \"recovered 0 messages\" and exits 0",
     [(B, "recover {dir}/empty.mcap -o {dir}/r.mcap")], []),
    ("usage errors exiting 1: `plot` bad extension or 0 x 0, `recover -o` = input, "
     "`export --channel /nope`, `replay --scenario moon`",
     [(B, "plot {dir}/good.mcap -o {dir}/x.jpg"), (B, "plot {dir}/good.mcap -o {dir}/x.png --width 0 --height 0"),
      (B, "recover {dir}/half.mcap -o {dir}/half.mcap"),
      (B, "export {dir}/good.mcap -o {dir}/e.csv --channel /nope"),
      (B, "replay {dir}/land.mcap --against sim --scenario moon")], []),
    ("config: `baud = 12345` is accepted",
     [(BB, "land --config {dir}/baud12345.toml")], []),
    ("config: a TOML syntax error in a `[servos` header names the wrong field",
     [(BB, "land --config {dir}/header.toml")], []),
    ("config: a missing plant-parameters file exits 1",
     [(BB, "land --scenario {dir}/noplant.toml"), (BB, "sim --scenario {dir}/noplant.toml")], []),
    ("config: `--scenario moon` does not list the built-in scenarios",
     [(BB, "land --scenario moon"), (BB, "sim --scenario moon")], []),
    ("config: `--seed -1` gives an unclear message",
     [(BB, "land --seed -1"), (B, "land --seed -1"), (B, "sim --seed -1")], []),
    ("config: `export -o DIR/` fails when DIR does not exist",
     [(B, "export {dir}/good.mcap -o {dir}/nodir/")], []),
    ("config: `[run] control = \"hold\"` in a scenario is accepted and never read",
     [(BB, "land --scenario {dir}/hold.toml")], []),
    ("CI: no fmt or clippy gate (the gates were already in `.ci/run` at the old state: commit "
     "cbb39bd, \"CI gates fmt, clippy\", predates it; against the tree before it, "
     "`LG_TREE=<checkout of cbb39bd~1> cargo test --test ci_rules` fails all 3 tests)", [],
     ["ci_rules::ci_gates_formatting_and_clippy_with_warnings_denied"]),
    ("CI: `unwrap_used` only a warning", [],
     ["ci_rules::the_workspace_denies_unwrap_expect_and_print_stdout"]),
    ("CI: external-tool tests skip behind three different gates", [],
     ["ci_rules::tests_that_need_an_external_tool_skip_through_the_one_helper"]),
    ("(found while there; before = PREV) `land --note` / `run --note` without `--record` has no effect",
     [(B, "land --note hello"), (B, "land --note hello --plot {dir}/n.png"), (B, "run --note hello")], []),
    ("(found while there; before = PREV) a bad `sweep --vary` names a line of an internal TOML",
     [(B, "sweep --scenario flat --out {dir}/sw1 --vary terrain.nosuch=1"),
      (B, "sweep --scenario flat --out {dir}/sw2 --vary initial.height=0.5,1000"),
      (B, "sweep --scenario flat --out {dir}/sw3 --vary nosec.x=1")], []),
]


def cell(s):
    return s.replace("|", "\\|")


def seen(r):
    return "killed at 30 s" if r["hang"] == "yes" else r["seen"]


def lookup(table, name):
    keys = [k for k, r in after.items() if r["table"] == table and r["case"] == name]
    if not keys:
        sys.exit(f"no case {table}: {name}")
    return keys


out = []
w = out.append
w("# Bad input: before and after issue 9")
w("")
if prev:
    w(f"Generated by `tests/bad_input_before_after.sh OLD_TREE PREV_BIN` (`OLD_TREE` a built checkout")
    w(f"of `{old_rev}`, the state before the issue-9 work; `PREV_BIN` = `{prev_name}`, see \"Items\");")
    w("do not edit by hand. \"Before\" is the binary")
else:
    w("Generated by `tests/bad_input_before_after.sh OLD_TREE` (`OLD_TREE` a built checkout of")
    w(f"`{old_rev}`, the state before the issue-9 work); do not edit by hand. \"Before\" is the binary")
w(f"of `{old_rev}`, \"now\" the binary of this tree (`{new_rev}`). Both run the tables of this tree:")
w("its fixtures, its configuration files and its simulated buses (`tests/bad_input_support`,")
w("`LG_BAD_INPUT_BIN`). A case passes when the exit code is the expected one, the output holds the")
w("expected text (and lacks the forbidden one), nothing panicked and the process ended within 30 s.")
w("")
w("Reading the \"before\" column: a case fails before for any difference, including messages")
w("worded differently and options or subcommands the old binary did not have (`sweep`,")
w("`scan --config`, `--echo-cancel`); \"killed at 30 s\" means the old binary was still running")
w("when the limit killed it (a spin, or an input it accepted and started a landing or a")
w("simulation with). In the bench table all cases share one simulated bus per kind, so a write")
w("the old binary accepted (inverted limits) is still on the servo for later cases.")
w("")

# Per-subcommand counts.
w("## Count per subcommand")
w("")
w("| table | subcommand | cases | pass before | pass now | failed before, pass now |")
w("|---|---|---|---|---|---|")
groups = OrderedDict()
for k, r in after.items():
    groups.setdefault((r["table"], r["sub"]), []).append(k)
tot = [0, 0, 0, 0]
for (table, sub), keys in sorted(groups.items()):
    n = len(keys)
    pb = sum(before[k]["result"] == "pass" for k in keys if k in before)
    pn = sum(after[k]["result"] == "pass" for k in keys)
    fixed = sum(before.get(k, {}).get("result") != "pass" and after[k]["result"] == "pass" for k in keys)
    tot = [tot[0] + n, tot[1] + pb, tot[2] + pn, tot[3] + fixed]
    w(f"| {table} | {sub} | {n} | {pb} | {pn} | {fixed} |")
w(f"| **all** | | **{tot[0]}** | **{tot[1]}** | **{tot[2]}** | **{tot[3]}** |")
w("")
worse = [k for k in after if before.get(k, {}).get("result") == "pass" and after[k]["result"] != "pass"]
w(f"Cases that passed before and fail now: {len(worse)}.")
w("")

# Items of the issue.
w("## Items of issue 9")
w("")
w("One row per item of the issue's list: the tests that cover it and what they gave against the")
w("pre-fix state. Table cases are named `table: arguments`; other tests `file::test`, run with")
w("`LG_BAD_INPUT_BIN` set to the old binary (`signals_cli`, which runs the binary) or `LG_TREE`")
w("set to the old checkout (`ci_rules`, which reads `.ci/run`, `Cargo.toml` and the test sources).")
if prev:
    w(f"The last two rows were fixed after the issue-9 work; their \"before\" is `{prev_name}`, a")
    w("build of the tree just before those fixes (`sweep` did not exist at the old state).")
w("")
w("| item | covered by | before | now | fails before? |")
w("|---|---|---|---|---|")
for item, cases, tests in ITEMS:
    # The two defects fixed after the issue-9 work: "before" is the build just before the fix.
    late = "before = PREV" in item
    if late:
        item = item.replace("PREV", f"`{prev_name}`" if prev else "(no PREV_BIN given) " + old_rev)
    base = prev if late and prev else before
    cov, bef, now = [], [], []
    failed_before, pass_now = False, True
    for table, name in cases:
        for k in lookup(table, name):
            b, a = base.get(k), after[k]
            cov.append(f"{table}: `{cell(name)}`")
            bef.append(f"{seen(b)} ({'pass' if b['result'] == 'pass' else 'fail'})" if b else "not run")
            now.append(f"{seen(a)} ({'pass' if a['result'] == 'pass' else 'fail'})")
            failed_before |= b is not None and b["result"] != "pass"
            pass_now &= a["result"] == "pass"
    for t in tests:
        b, n = other.get(t, ("not run", "not run"))
        cov.append(f"`{t}`")
        bef.append(b.lower())
        now.append(n.lower())
        failed_before |= b == "FAIL"
        pass_now &= n == "pass"
    verdict = "yes" if failed_before else "**no**"
    if not pass_now:
        verdict += " (**fails now**)"
    w(f"| {cell(item)} | {'<br>'.join(cov)} | {'<br>'.join(bef)} | {'<br>'.join(now)} | {verdict} |")
w("")

# Every case.
w("## Every case")
w("")
w("Exit code expected, seen before, seen now (\"killed at 30 s\": still running at the limit);")
w("the last column says why a case failed before.")
for table in (B, BB):
    subs = sorted({r["sub"] for r in after.values() if r["table"] == table})
    for sub in subs:
        w("")
        w(f"### {table}: {sub}")
        w("")
        w("| case | expected | before | now | why it failed before |")
        w("|---|---|---|---|---|")
        for k, a in after.items():
            if a["table"] != table or a["sub"] != sub:
                continue
            b = before.get(k)
            bs = f"{seen(b)}{'' if b['result'] == 'pass' else ' ✗'}" if b else "not run"
            ns = f"{seen(a)}{'' if a['result'] == 'pass' else ' ✗'}"
            why = cell(b["why"]) if b and b["result"] != "pass" else ""
            w(f"| `{cell(a['case'])}` | {a['expected']} | {bs} | {ns} | {why} |")
print("\n".join(out))
