"""Crash harness, many rounds: SIGKILL each command at seeded random moments and resume it.

Each round kills the command's main process 1..--max-kills times (a resumed run may be killed
again), runs it to the end, and compares every output with an uninterrupted run (timing fields
aside); after each kill every file under a finished name is read back with the project's
readers. A kill counts only when it lands mid-work, once the output folder holds something;
one that lands in start-up is retried later. Prints, per command, "N mid-work kills (M more
before any output, retried), N identical resumes, 0 partial files read".

    python benchmarks/crash_resume.py --rounds 100                  # every command
    python benchmarks/crash_resume.py --rounds 20 --commands train demo --max-kills 2
    python benchmarks/crash_resume.py --races 20 --rounds 0    # two runs into one output
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from crash_util import crash_rounds, make_commands, race_rounds  # noqa: E402

NAMES = ["simulate", "prepare", "train", "evaluate", "localize", "demo"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rounds", type=int, default=100)
    ap.add_argument("--commands", nargs="+", default=NAMES, choices=NAMES)
    ap.add_argument("--max-kills", type=int, default=1, help="kills per round, at most")
    ap.add_argument("--races", type=int, default=0, help="rounds of two concurrent runs")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", type=Path, help="also write the tallies here")
    args = ap.parse_args()
    results, ok = {}, True
    with tempfile.TemporaryDirectory(prefix="r2l-crash-") as tmp:
        commands = make_commands(Path(tmp))
        for name in args.commands if args.races else []:
            race = race_rounds(commands[name], Path(tmp), args.races, args.seed)
            print(race.summary(name), flush=True)
            for problem in race.problems:
                print("  ", problem)
            ok &= not race.problems
            results[f"{name} races"] = dict(vars(race))
        for name in args.commands if args.rounds else []:
            tally = crash_rounds(commands[name], Path(tmp), args.rounds, args.seed,
                                 log=lambda s: print(s, file=sys.stderr, flush=True),
                                 max_kills=args.max_kills)  # fmt: skip
            print(tally.summary(name), flush=True)
            for problem in tally.partial + tally.mismatches + tally.leftovers:
                print("  ", problem)
            ok &= not (tally.partial or tally.mismatches or tally.leftovers or tally.orphans)
            ok &= tally.resumes == tally.rounds and tally.kills >= tally.rounds  # all mid-work
            results[name] = dict(vars(tally))
    if args.json:
        args.json.write_text(json.dumps(results, indent=2) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
