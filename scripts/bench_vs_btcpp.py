"""bt-core and BehaviorTree.CPP's tracer, alternated on the same trees (see bench-vs-btcpp)."""
import os
import re
import statistics
import subprocess
import sys
import tempfile

harness, bt_trace, rounds = sys.argv[1], sys.argv[2], int(sys.argv[3])
small = "bt-core/tests/conformance/bench/tree-b10-d3-mixed.xml"


def run(cmd):
    return subprocess.run(cmd, check=True, capture_output=True, text=True).stdout


def harness_bench(extra, reps, ticks=True):
    timing = [] if ticks else ["--seconds", "0.05", "--repeat", "1"]
    out = run([harness, "bench", *extra, "--parse-reps", str(reps), *timing])
    parse = float(re.search(r"parse\+instantiate .*?median_ms=([0-9.]+)", out).group(1))
    ticks = float(re.search(r"^median ticks_per_s=([0-9.]+)", out, re.M).group(1))
    return parse, ticks


def ours(xml, reps, ticks=True):
    timing = [] if ticks else ["--ticks", "1"]
    out = run([bt_trace, "bench", xml, "--bb", "yes=true", "--bb", "no=false",
               "--parse-reps", str(reps), *timing])
    m = re.search(r"bt-bench nodes=(\d+) parse_ms=([0-9.]+) ticks_per_s=([0-9.]+)", out)
    return int(m.group(1)), float(m.group(2)), float(m.group(3))


def parse_pair(xml, args, reps, harness_first):
    """Both parse medians taken one right after the other (this machine's speed moves by up
    to 1.7x over seconds to minutes, and the two programs' parse runs were otherwise several
    seconds of ticking apart); the order alternates between rounds."""
    if harness_first:
        theirs = harness_bench(args, reps, ticks=False)[0]
        n, mine, _ = ours(xml, reps, ticks=False)
    else:
        n, mine, _ = ours(xml, reps, ticks=False)
        theirs = harness_bench(args, reps, ticks=False)[0]
    return n, mine, theirs


with tempfile.TemporaryDirectory() as tmp:
    big = os.path.join(tmp, "tree-b10-d5-mixed.xml")
    # The harness writes the tree it generates; a short run, only for the file.
    run([harness, "bench", "--branching", "10", "--depth", "5", "--dump-xml", big,
         "--seconds", "0.1", "--repeat", "1", "--parse-reps", "1"])
    # Parses per median: 200 of the small tree (a parse takes a fraction of a millisecond, and
    # 20 of them a few milliseconds, short enough for one burst of other work to move the
    # median), 20 of the big one, the same count on both sides.
    for xml, args, reps in [(small, ["--branching", "10", "--depth", "3"], 200),
                            (big, ["--branching", "10", "--depth", "5"], 20)]:
        rows = []
        for r in range(rounds):
            n, op, tp = parse_pair(xml, args, reps, harness_first=r % 2 == 0)
            _, tt = harness_bench(args, reps)
            _, _, ot = ours(xml, reps)
            rows.append((tp, tt, op, ot, tp / op))
            print(f"bt-vs-btcpp-round nodes={n} round={r + 1} bt_ticks_per_s={ot:.1f} "
                  f"btcpp_ticks_per_s={tt:.1f} bt_parse_ms={op:.3f} btcpp_parse_ms={tp:.3f} "
                  f"parse_ratio={tp / op:.1f}", flush=True)
        med = [statistics.median(c) for c in zip(*rows)]
        tp, tt, op, ot, pr = med
        print(f"bt-vs-btcpp nodes={n} ticks_ratio={ot / tt:.1f} parse_ratio={pr:.1f} "
              f"bt_ticks_per_s={ot:.1f} btcpp_ticks_per_s={tt:.1f} bt_parse_ms={op:.3f} "
              f"btcpp_parse_ms={tp:.3f}", flush=True)
