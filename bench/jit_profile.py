#!/usr/bin/env python3
"""Where the intersect kernel's time goes on lavapipe, measured in the code llvmpipe JITs.

    python3 bench/jit_profile.py count [--raywave BIN] [BENCH-RAYS ARGS...]
    python3 bench/jit_profile.py profile [--raywave BIN] [--out DIR] [BENCH-RAYS ARGS...]

`count` runs `raywave bench rays ARGS --reps 1` and `--reps 3` under valgrind's cachegrind
and reports the kernel's instructions per ray: the difference in instructions executed in
code without symbols (llvmpipe's JIT code) between the two runs, over the two extra
traversals of every ray (after a run that fills the shader caches, so that neither
counted run compiles). The count is exact and repeatable on a machine whose timings are
not (shared cores, no hardware counters in the VM), so it tells two versions of a kernel
apart where alternated timings cannot; it does not see memory stalls, so incoherent rays
on large scenes still need the timings. Needs valgrind (`apt-get install valgrind`). Give
one set (`--sets coherent`): the count is over all sets run.

`profile` runs the same command once under `perf record`, with GALLIVM_DEBUG=asm (llvmpipe
prints the machine code of every shader it compiles) and the shader caches off. The JIT
code has no symbols, so the script finds where the kernel was loaded: the base address at
which the sampled addresses fall on the listing's instruction boundaries (99% or more of
them for the right base, about a fifth for a wrong one). It writes DIR/annotated.txt (the
kernel's listing with each instruction's share of the samples) and prints the shares of
the storage-buffer load sequences per binding, the vector arithmetic, spills and the rest.
Needs perf (`apt-get install linux-perf`).

Defaults: `--tris 100000 --rays 262144 --sets coherent`, BIN target/release/raywave.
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
    binary, out, rest = "target/release/raywave", "bench-out/jit-profile", []
    i = 0
    while i < len(argv):
        if argv[i] == "--raywave":
            binary, i = argv[i + 1], i + 2
        elif argv[i] == "--out":
            out, i = argv[i + 1], i + 2
        else:
            rest.append(argv[i])
            i += 1
    return binary, out, rest or DEFAULT_ARGS


def arg_value(args, name, default):
    return int(args[args.index(name) + 1]) if name in args else default


def unsymbolised_instructions(binary, args, reps):
    """Instructions executed in code without symbols, from one cachegrind run."""
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "cg.out")
        cmd = ["valgrind", "--tool=cachegrind", "--cache-sim=no", f"--cachegrind-out-file={out}",
               binary, "bench", "rays", *args, "--reps", str(reps)]
        subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        report = subprocess.run(["cg_annotate", out], check=True, capture_output=True, text=True).stdout
    for line in report.splitlines():
        if line.rstrip().endswith("???:???"):
            return int(line.split()[0].replace(",", ""))
    sys.exit("cg_annotate listed no code without symbols: did the kernel run?")


def count(binary, args):
    if shutil.which("valgrind") is None:
        sys.exit("valgrind is not installed: apt-get install valgrind")
    rays = arg_value(args, "--rays", 1000000)
    side = int(round(rays ** 0.5))  # bench rays rounds to a square image
    # Warm the shader caches first: a run that compiles counts the compile's unsymbolised
    # code (Mesa's NIR passes) too, and the difference would come out short by it.
    subprocess.run([binary, "bench", "rays", *args, "--reps", "1"], check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    one = unsymbolised_instructions(binary, args, 1)
    three = unsymbolised_instructions(binary, args, 3)
    per_ray = (three - one) / (2 * side * side)
    print(f"{binary} bench rays {' '.join(args)}: {per_ray:.0f} JIT instructions per ray")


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


def locate(funcs, order, samples):
    """The (function, base address) that puts the most samples on instruction boundaries."""
    best = (0, None, 0)
    top = [ip for ip, _ in samples.most_common(3)]
    for f in order:
        offsets = funcs[f]
        if len(offsets) < 200:
            continue  # texture-sampling trampolines and the like
        for ip in top:
            for off in offsets:
                base = ip - off
                hits = sum(c for a, c in samples.items() if (a - base) in offsets)
                if hits > best[0]:
                    best = (hits, f, base)
    return best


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
    env = dict(os.environ, GALLIVM_DEBUG="asm", RAYWAVE_NO_CACHE="1", MESA_SHADER_CACHE_DISABLE="1")
    cmd = ["perf", "record", "-F", "4000", "-o", data, binary, "bench", "rays", *args]
    run = subprocess.run(cmd, env=env, capture_output=True, text=True, check=True)
    funcs, order = listing(run.stderr)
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
    hits, func, base = locate(funcs, order, samples)
    if func is None or hits < 0.9 * jit:
        sys.exit(f"no listing matched the samples ({hits} of {jit}): was the kernel compiled in this run?")
    offsets = funcs[func]
    rows = [(offsets[o], samples.get(base + o, 0) / hits) for o in sorted(offsets)]
    with open(os.path.join(out, "annotated.txt"), "w") as f:
        for o, (ins, share) in zip(sorted(offsets), rows):
            f.write(f"{100 * share:6.2f}% {o:6x}: {ins}\n")
    print(f"{jit} of {total} samples in JIT code; {hits} ({100 * hits / jit:.1f}%) on the instructions of "
          f"{func.split('#')[0]} loaded at {base:#x}; listing in {out}/annotated.txt")
    for kind, share in classify(rows).most_common():
        print(f"{100 * share:6.1f}%  {kind}")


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
