#!/usr/bin/env python3
"""Where the intersect kernel's time goes on lavapipe, measured in the code llvmpipe JITs.

    python3 bench/jit_profile.py count [--raywave BIN] [BENCH-RAYS ARGS...]
    python3 bench/jit_profile.py count [--raywave BIN] -- RAYWAVE ARGS...
    python3 bench/jit_profile.py profile [--raywave BIN] [--out DIR] [BENCH-RAYS ARGS...]
    python3 bench/jit_profile.py profile [--raywave BIN] [--out DIR] -- RAYWAVE ARGS...

`count` runs `raywave bench rays ARGS --reps 1` and `--reps 3` under valgrind's cachegrind
and reports the kernel's instructions per ray: the difference in instructions executed in
code without symbols (llvmpipe's JIT code) between the two runs, over the two extra
traversals of every ray (after a run under valgrind that fills the shader caches, so that
neither counted run compiles: a native run does not do, since under valgrind's emulated CPU
llvmpipe compiles again). The code counted is the code llvmpipe compiles for that CPU. The count is exact and repeatable on a machine whose timings are
not (shared cores, no hardware counters in the VM), so it tells two versions of a kernel
apart where alternated timings cannot; it does not see memory stalls, so incoherent rays
on large scenes still need the timings. Needs valgrind (`apt-get install valgrind`). Give
one set (`--sets coherent`): the count is over all sets run. After `--` it counts any
raywave command instead (such as `render scenes/whitted.toml -o /tmp/w.png`): the JIT
instructions of one run with warm caches, in total, to compare two binaries or options on
the same command.

`profile` runs the same command once under `perf record`, with GALLIVM_DEBUG=asm (llvmpipe
prints the machine code of every shader it compiles), the shader caches off and one device
compiling (RAYWAVE_PARALLEL_COMPILE=0, so that two listings do not interleave). After `--`
it runs any raywave command instead, such as `render scenes/whitted.toml -o /tmp/w.png`.
The JIT code has no symbols, so the script finds where each kernel was loaded: the base
address at which the sampled addresses fall on a listing's instruction boundaries (99% or
more of them for the right base, about a fifth for a wrong one). It does so kernel by
kernel, hottest first, each time setting the matched samples aside, down to kernels with 2%
of the samples. Listings are named by compile order (`cs_co_variant#N`: the Nth function
of the listing), not by raywave's kernel names; `render --kernel-times` gives the kernels'
shares to match them by. For each kernel it writes DIR/kernel-N.txt (the listing with each
instruction's share of that kernel's samples) and prints the shares of the storage-buffer
load sequences per binding, the vector arithmetic, spills and the rest. Needs perf
(`apt-get install linux-perf`).

Defaults (each standing unless given): `--tris 100000 --rays 262144 --sets coherent`, BIN
target/release/raywave. `count` takes one value per list option (one mesh, one set).
"""
import collections
import os
import re
import shutil
import subprocess
import sys
import tempfile

DEFAULT_ARGS = ["--tris", "100000", "--rays", "262144", "--sets", "coherent"]


def parse(argv):
    """(binary, out, raywave command line): `bench rays ARGS`, or what follows `--`."""
    binary, out, rest = "target/release/raywave", "bench-out/jit-profile", []
    i = 0
    while i < len(argv):
        if argv[i] == "--":
            return binary, out, argv[i + 1:]
        if argv[i] == "--raywave":
            binary, i = argv[i + 1], i + 2
        elif argv[i] == "--out":
            out, i = argv[i + 1], i + 2
        else:
            rest.append(argv[i])
            i += 1
    for k in range(0, len(DEFAULT_ARGS), 2):  # each default stands unless given
        name = DEFAULT_ARGS[k]
        if name not in rest and not (name == "--tris" and "--mesh" in rest):
            rest += DEFAULT_ARGS[k:k + 2]
    return binary, out, ["bench", "rays", *rest]


def arg_value(args, name, default):
    return int(args[args.index(name) + 1]) if name in args else default


def unsymbolised_instructions(binary, args, reps):
    """Instructions executed in code without symbols, from one cachegrind run."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cg.out")
        reps_args = [] if reps is None else ["--reps", str(reps)]
        cmd = ["valgrind", "--tool=cachegrind", "--cache-sim=no", f"--cachegrind-out-file={out}",
               binary, *args, *reps_args]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        report = subprocess.run(["cg_annotate", out], check=True, capture_output=True, text=True).stdout
    for line in report.splitlines():
        if line.rstrip().endswith("???:???"):
            return int(line.split()[0].replace(",", ""))
    sys.exit("cg_annotate listed no code without symbols: did the kernel run?")


# Options of `bench rays` that take lists: each value past the first adds rows, and so rays.
LIST_OPTIONS = ("--tris", "--sets", "--bvh-layout", "--workgroup-size", "--backend", "--ray-order")


def count(binary, args):
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed: apt-get install valgrind")
    if args[:2] != ["bench", "rays"]:
        # Any command: the total of one warm run, after a run that fills the caches.
        unsymbolised_instructions(binary, args, None)
        total = unsymbolised_instructions(binary, args, None)
        print(f"{binary} {' '.join(args)}: {total / 1e6:.1f} M JIT instructions")
        return
    for name in LIST_OPTIONS:
        if name in args and "," in args[args.index(name) + 1]:
            sys.exit(f"count divides by one set's rays: give {name} one value")
    rays = arg_value(args, "--rays", 1000000)
    side = int(round(rays ** 0.5))  # bench rays rounds to a square image
    # Warm the shader caches first, under valgrind: a run that compiles counts the compile's
    # unsymbolised code (Mesa's NIR passes) too, and the difference would come out short by
    # it. A native run does not do: under valgrind's emulated CPU llvmpipe compiles again.
    unsymbolised_instructions(binary, args, 1)
    one = unsymbolised_instructions(binary, args, 1)
    three = unsymbolised_instructions(binary, args, 3)
    per_ray = (three - one) / (2 * side * side)
    print(f"{binary} {' '.join(args)}: {per_ray:.0f} JIT instructions per ray")


def listing(text):
    """{function name: {offset: instruction}} from GALLIVM_DEBUG=asm output, in order."""
    funcs, order, cur = {}, [], None
    for line in text.splitlines():
        m = re.match(r"^([A-Za-z_][A-Za-z0-9_]*):$", line)
        if m:
            cur = f"{m.group(1)}#{len(order)}"
            order.append(cur)
            funcs[cur] = {}
            continue
        m = re.match(r"^\s*([0-9a-f]+):\t(.*)$", line)
        if m and cur:
            funcs[cur][int(m.group(1), 16)] = m.group(2).strip()
    return funcs, order


def locate(funcs, names, samples):
    """(samples, function, base address): the listing and load address that put the most
    samples on instruction boundaries. Candidates are scored on the 200 hottest addresses."""
    top = [a for a, _ in samples.most_common(200)]
    best = (0, None, 0)
    for f in names:
        offsets = funcs[f]
        if len(offsets) < 200:
            continue  # texture-sampling trampolines and the like
        for ip in top[:3]:
            for off in offsets:
                base = ip - off
                score = sum(1 for a in top if (a - base) in offsets)
                if score > best[0]:
                    best = (score, f, base)
    if best[1] is None:
        return 0, None, 0
    _, f, base = best
    return sum(c for a, c in samples.items() if (a - base) in funcs[f]), f, base


LANE_LOAD = re.compile(r"^(testb|vpextrb|vpextrd|sarl|cmpl|jae|movslq|cltq|vpinsrd|orl|jmp|je|jne|"
                       r"vpblendd|vblendps|movl|movq|vmovd|vmovss)\b")
DESCRIPTOR = re.compile(r"^movq\s+(\d+)\(%r(?!sp)\w+\), %r\w+")


def classify(rows):
    """Shares of the samples by kind of instruction. A storage-buffer load is llvmpipe's
    lane loop: lane test, the descriptor's base and size, then per component a bounds test
    and an insert; it is named by its descriptor's offset (256 bytes per binding)."""
    shares = collections.Counter()
    binding, since = None, 99
    for ins, share in rows:
        m = DESCRIPTOR.match(ins)
        if m and int(m.group(1)) % 256 == 0 and int(m.group(1)) > 0:
            binding, since = int(m.group(1)), 0
        else:
            since += 1
        op = ins.split()[0]
        if "(%rsp" in ins and op.startswith("vmov"):
            kind = "spills and reloads"
        elif binding is not None and since < 12 and LANE_LOAD.match(ins):
            kind = f"storage-buffer loads, descriptor offset {binding}"
        elif re.match(r"^v(add|sub|mul|min|max|div|fmadd|fmsub|fnmadd|fnmsub|cmp|rcp|sqrt|and|or|xor|andn)"
                      r"[a-z]*p[sd]$", op):
            kind = "float vector arithmetic"
        elif op.startswith(("vp", "vblendv", "vmovmsk", "vbroadcast", "vshuf", "vinsert", "vextract", "vperm")):
            kind = "integer vector and mask operations"
        elif op.startswith("j") or op in ("test", "testb", "testl", "cmpl", "cmpq", "vptest"):
            kind = "branches and tests"
        else:
            kind = "other scalar"
        shares[kind] += share
    return shares


def profile(binary, args, out):
    if shutil.which("perf") is None:
        sys.exit("perf is not installed: apt-get install linux-perf")
    os.makedirs(out, exist_ok=True)
    data = os.path.join(out, "perf.data")
    env = dict(os.environ, GALLIVM_DEBUG="asm", RAYWAVE_NO_CACHE="1", MESA_SHADER_CACHE_DISABLE="1",
               RAYWAVE_PARALLEL_COMPILE="0")
    cmd = ["perf", "record", "-F", "4000", "-o", data, binary, *args]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    funcs, order = listing(run.stderr)
    kernels = [f for f in order if f.startswith("cs_co_variant")]  # the shader bodies
    ips = subprocess.run(["perf", "script", "-i", data, "-F", "ip,dso"], capture_output=True, text=True,
                         check=True).stdout
    samples, total = collections.Counter(), 0
    for line in ips.splitlines():
        parts = line.split()
        total += 1
        # perf names anonymous executable memory after a perf map it does not have.
        if len(parts) >= 2 and "perf-" in parts[1]:
            samples[int(parts[0], 16)] += 1
    jit = sum(samples.values())
    print(f"{jit} of {total} samples in JIT code, {len(kernels)} kernels in the listing")
    left = collections.Counter(samples)
    while kernels:
        hits, func, base = locate(funcs, kernels, left)
        if func is None or hits < 0.02 * jit:
            break
        offsets = funcs[func]
        on_boundaries = hits / sum(c for a, c in left.items() if base <= a <= base + max(offsets))
        rows = [(offsets[o], left.get(base + o, 0) / hits) for o in sorted(offsets)]
        name = f"kernel-{func.split('#')[1]}.txt"
        with open(os.path.join(out, name), "w") as f:
            for o, (ins, share) in zip(sorted(offsets), rows):
                f.write(f"{100 * share:6.2f}% {o:6x}: {ins}\n")
        print(f"\n{func} ({len(offsets)} instructions, loaded at {base:#x}): {100 * hits / jit:.1f}% of the "
              f"JIT samples, {100 * on_boundaries:.1f}% of those in its range on its boundaries; {out}/{name}")
        for kind, share in classify(rows).most_common():
            print(f"{100 * share:6.1f}%  {kind}")
        for o in offsets:
            left.pop(base + o, None)
        kernels.remove(func)


def main():
    if len(sys.argv) < 2 or sys.argv[1] not in ("count", "profile"):
        sys.exit(__doc__)
    binary, out, args = parse(sys.argv[2:])
    if sys.argv[1] == "count":
        count(binary, args)
    else:
        profile(binary, args, out)


if __name__ == "__main__":
    main()
