#!/usr/bin/env python3
"""Instructions per scenario-evaluation, by stage of the simulation loop.

Every stage of the lockstep loop is inlined into one function (pulp's dispatch of the loop), so
callgrind's per-function counts put nearly everything under one name. This script counts per
instruction instead and attributes each instruction by its inline call chain (the debug line tables
record which function each inlined instruction came from): the frame just inside `Lanes::step` is its
stage (`control`, `localize`, `step_on`, `project`, `measure`); deeper frames with `--depth`. Functions
that are not inlined (the lane-by-lane general cases) are listed as `[own] name`.

It runs `evaluate_many K MODE 1` and `evaluate_many K MODE 2` under callgrind and reports the
difference divided by K, so that building the scenarios is not counted (the same method as the
figures of docs/PERFORMANCE.md). Build the example with line tables first:

    CARGO_PROFILE_RELEASE_DEBUG=line-tables-only cargo build --release -p evoadapt-sim \\
        --example evaluate_many --target-dir target/lines
    python3 sim/benches/stage_profile.py target/lines/release/examples/evaluate_many 8 lockstep

Needs valgrind and binutils' addr2line. The counts are exact and repeatable; they are instructions,
not time.
"""

import argparse
import collections
import os
import subprocess
import sys
import tempfile


def instruction_counts(binary, k, mode, repeats, preset):
    """Instructions executed at each address of `binary` (not of the libraries) in one run."""
    with tempfile.TemporaryDirectory() as directory:
        out = os.path.join(directory, "callgrind.out")
        subprocess.run(
            ["valgrind", "--tool=callgrind", "--dump-instr=yes", "--compress-pos=no",
             "--compress-strings=no", "--dump-line=no", f"--callgrind-out-file={out}", binary, str(k), mode, str(repeats), preset],
            check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        counts = collections.Counter()
        target = os.path.realpath(binary)
        in_binary = skip_call_cost = False
        with open(out) as lines:
            for line in lines:
                if line.startswith("ob="):
                    in_binary = os.path.realpath(line[3:].strip()) == target
                elif line.startswith("calls="):
                    # The next cost line is the call's inclusive cost, not an instruction's own.
                    skip_call_cost = True
                elif line.startswith("0x"):
                    if skip_call_cost:
                        skip_call_cost = False
                    elif in_binary:
                        address, cost = line.split()[:2]
                        counts[int(address, 16)] += int(cost)
        return counts


def inline_chains(binary, addresses):
    """Each address's chain of (inlined) function names, outermost first, without generic arguments."""
    result = subprocess.run(["addr2line", "-i", "-f", "-C", "-a", "-e", binary],
                            input="\n".join(hex(a) for a in addresses), capture_output=True, text=True,
                            check=True).stdout.splitlines()
    chains, current, i = {}, None, 0
    while i < len(result):
        line = result[i]
        if line.startswith("0x"):
            current = int(line, 16)
            chains[current] = []
            i += 1
            continue
        chains[current].append(line.split("<")[0].removeprefix("evoadapt_sim::"))
        i += 2  # a function's name, then its file and line
    return {a: chain[::-1] for a, chain in chains.items()}


def stage_of(chain, depth):
    """The frames just inside the loop's `step` (called from `with_simd`), or the outermost own function.

    Where `with_simd` is the function pulp's dispatch compiled it into (one lane: nothing else is
    inlined around it), the line tables name that frame after the function, `…::vectorize::imp_fastcall`.
    """
    for k in range(1, len(chain)):
        if chain[k] == "step" and (chain[k - 1] == "with_simd" or chain[k - 1].endswith("vectorize::imp_fastcall")):
            return " > ".join(chain[k + 1:k + 1 + depth]) or "step"
    return "[own] " + (chain[0] if chain else "?")


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("binary", help="evaluate_many built with line tables")
    parser.add_argument("k", type=int, nargs="?", default=8, help="scenarios (lanes), default 8")
    parser.add_argument("mode", nargs="?", default="lockstep", help="as evaluate_many's, default lockstep")
    parser.add_argument("--preset", default="paper", help="the scenario preset, as evaluate_many's")
    parser.add_argument("--depth", type=int, default=1, help="inline frames below the stage to show")
    parser.add_argument("--steps", type=float, default=24000.0,
                        help="physics steps per evaluation, for the per-lane-step column (default 24000: "
                             "the paper preset's 240 s at 100 Hz; an evaluation that stops early takes fewer)")
    args = parser.parse_args()
    once = instruction_counts(args.binary, args.k, args.mode, 1, args.preset)
    twice = instruction_counts(args.binary, args.k, args.mode, 2, args.preset)
    per_evaluation = {a: (twice[a] - once.get(a, 0)) / args.k for a in twice}
    chains = inline_chains(args.binary, sorted(per_evaluation))
    stages = collections.Counter()
    for address, count in per_evaluation.items():
        stages[stage_of(chains.get(address, []), args.depth)] += count
    total = sum(stages.values())
    print(f"{'per evaluation':>15} {'per lane-step':>14}  stage")
    for stage, count in stages.most_common():
        if abs(count) >= total * 0.002:
            print(f"{count / 1e3:14.0f}k {count / args.steps:14.1f}  {stage}")
    print(f"{total / 1e6:14.3f}M {total / args.steps:14.1f}  total")


if __name__ == "__main__":
    sys.exit(main())
