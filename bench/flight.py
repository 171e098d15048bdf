"""The exported flight code's cost and cross builds (issue 25): make bench's figures, make flight-cross.

  python bench/flight.py [--cross] [--json FILE]

``cost`` (make bench, bench/bench.py): the time per step of the exported ``adrc`` in double and single
precision on this machine (bench/flight_harness.c over a recorded closed loop, timed in C), its operation
counts (CasADi's instructions of the step and of init's observer entries), the stack of step and init
(``-fstack-usage``), the code size (``size`` of the object) and the structs' sizes; the same sizes and
stacks for the Cortex-M4F build where arm-none-eabi-gcc is installed.

``--cross`` (make flight-cross): the Cortex-M4F build (single precision, newlib), its size and stack, and
the double-precision software-in-the-loop replay on aarch64 under qemu-user against x86-64: the same
recorded measurements, the outputs compared bit for bit with the native build's and with ``pvtol.simulate``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import pvtol  # noqa: E402
from pvtol.engines import flight_code  # noqa: E402

HARNESS = ROOT / "bench" / "flight_harness.c"
CONTROLLER = "adrc"
SAMPLE_PERIOD = 0.02
#: the Cortex-M4F build: single-precision FPU, hard float ABI, Thumb-2
M4_FLAGS = ("-mcpu=cortex-m4", "-mthumb", "-mfpu=fpv4-sp-d16", "-mfloat-abi=hard")
M4_CC, M4_SIZE = "arm-none-eabi-gcc", "arm-none-eabi-size"
A64_CC, QEMU = "aarch64-linux-gnu-gcc", "qemu-aarch64"
A64_SYSROOT = "/usr/aarch64-linux-gnu"
#: the Debian packages of the cross toolchains
PACKAGES = {
    M4_CC: "gcc-arm-none-eabi libnewlib-arm-none-eabi",
    M4_SIZE: "gcc-arm-none-eabi",
    A64_CC: "gcc-aarch64-linux-gnu",
    QEMU: "qemu-user",
    f"{A64_SYSROOT}/lib": "libc6-arm64-cross",
}
#: the closed loop the measurements are recorded from: wind, noise on every channel, a delay
SCENARIO = {"wind_seed": 3, "noise": {"x_v": 0.002, "y_v": 0.002, "alpha": 0.001, "theta": 0.001}, "delay": 0.01}


def missing(*tools):
    """The tools of ``tools`` not on PATH (and qemu's aarch64 libraries), with the Debian packages to install."""
    gone = [t for t in tools if shutil.which(t) is None]
    if QEMU in tools and QEMU not in gone and not Path(A64_SYSROOT, "lib").is_dir():
        gone.append(f"{A64_SYSROOT}/lib")
    pkgs = " ".join(dict.fromkeys(w for t in gone for w in PACKAGES[t].split()))
    return (f"{', '.join(gone)} not installed (apt-get install {pkgs})") if gone else None


#: the controller's choices of issue 32 all on, as the flight code carries them
EVERY_CHOICE = {
    "observer_input": "applied",
    "controller_limits": {"u2_max": 10.0},
    "controller_actuator_lag": 0.02,
    "observer_start": "measured",
    "estimator": "current",
}


def export(out, precision="double", controller=CONTROLLER, **kw):
    return pvtol.export(controller, SAMPLE_PERIOD, out, precision=precision, delay=SCENARIO["delay"], **kw)


def build_flags(precision):
    return [
        *flight_code.WARNING_FLAGS,
        *flight_code.MATH_FLAGS,
        "-O2",
        *(["-Wdouble-promotion"] if precision == "single" else []),
    ]


#: the library's functions and the static functions of its file each calls (pvtol/engines/templates/flight)
CALLS = {
    "step": ("law",),
    "law": ("sq", "fmin", "fmax", "sign"),
    "init": ("observer_entries", "reset", "phi_psi", "apply"),
    "observer_entries": ("sq", "fmin", "fmax", "sign"),
    "phi_psi": ("find", "matmul"),
    "apply": ("find",),
}


def object_cost(exp, cc="gcc", size="size", extra=()):
    """{text, data, bss (bytes, ``size``), stack: {step, init} (bytes, ``-fstack-usage``)} of the library's object.

    A function's stack is its own frame plus the deepest of those of the file's functions it calls that the
    compiler did not inline (``CALLS``), so the figure is the deepest use of the library's code; the math
    library's functions (libm) are not counted.
    """
    d, stem = Path(exp.directory), f"pvtol_{exp.meta['c_name']}"
    obj = d / f"{stem}.{cc.replace('-', '_')}.o"
    subprocess.run(
        [cc, *build_flags(exp.meta["precision"]), *extra, "-fstack-usage", "-c", str(d / f"{stem}.c"), "-o", str(obj)],
        check=True,
        capture_output=True,
        text=True,
    )
    su = {}
    for line in obj.with_suffix(".su").read_text().splitlines():
        where, nbytes, kind = line.split("\t")
        if "dynamic" in kind and "bounded" not in kind:
            raise AssertionError(f"{where}: a dynamic stack ({kind}): the export keeps fixed-size locals only")
        su[where.rsplit(":", 1)[-1]] = int(nbytes)
    P = exp.meta["prefix"]

    def deepest(fn):  # its frame and the deepest of its callees' (a callee inlined has no frame of its own)
        return su.get(P + fn, 0) + max([deepest(g) for g in CALLS.get(fn, ())] or [0])

    stack = {fn: deepest(fn) for fn in ("step", "init")}
    out = subprocess.run([size, str(obj)], check=True, capture_output=True, text=True).stdout.splitlines()
    text, data, bss = (int(v) for v in out[1].split()[:3])
    return {"text": text, "data": data, "bss": bss, "stack": stack, "frames": su}


def struct_sizes(exp, cc, extra=()):
    """sizeof of the library's structs for the target of ``cc`` (read from an object's symbol sizes, not run)."""
    d, P = Path(exp.directory), exp.meta["prefix"]
    src = d / "sizes.c"
    names = ("state", "controller", "params", "output")
    src.write_text(
        f'#include "pvtol_{exp.meta["c_name"]}.h"\n' + "".join(f"char sizeof_{n}[sizeof({P}{n})];\n" for n in names)
    )
    obj = d / f"sizes.{cc.replace('-', '_')}.o"
    subprocess.run(
        [cc, "-std=c99", *extra, "-fno-common", "-c", str(src), "-o", str(obj)],
        check=True,
        capture_output=True,
        text=True,
    )
    nm = shutil.which(cc.replace("gcc", "nm")) or "nm"
    rows = subprocess.run([nm, "-S", str(obj)], check=True, capture_output=True, text=True).stdout.splitlines()
    sizes = {ln.split()[-1][len("sizeof_") :]: int(ln.split()[1], 16) for ln in rows if "sizeof_" in ln}
    return {n: sizes[n] for n in names}


def recorded_run(controller=CONTROLLER, sample_period=SAMPLE_PERIOD, scenario=SCENARIO):
    """(t, z) of the samples of ``pvtol.simulate``'s closed loop, z with its noise (what the controller read),
    and the simulation's (observer state after each sample, {signal: value at each sample}), the numbers the
    exported step must reproduce there."""
    from pvtol.core import implementation
    from pvtol.core.generated import default_generated
    from pvtol.engines.vm import sampled_parts

    gen = default_generated()
    res = pvtol.simulate(controller, sample_period=sample_period, **scenario)
    dt = res.t[1] - res.t[0]
    impl = res.implementation  # what simulate ran
    n_steps = res.t.size - 1
    ds = implementation.step_inputs(impl, res.wind, n_steps, dt, scenario["wind_seed"], gen)
    parts = sampled_parts(gen, controller)
    at = np.flatnonzero(ds[:, 7])
    z = res.x[at][:, : parts.n_z].copy()
    z[:, parts.measured] += ds[at, 3:7]
    names = gen.controller(controller)["sampled"]["output_names"]
    return res.t[at], z, res.observer[at + 1], {n: res.signals[n][at] for n in names}


def samples_text(t, z) -> str:
    """The harness's input: the number of samples, then t and z of each, as exact hex floats."""
    return f"{len(t)}\n" + "".join(" ".join(float(v).hex() for v in (tj, *zj)) + "\n" for tj, zj in zip(t, z))


def build_harness(exp, cc="gcc", extra=(), out=None):
    d, stem = Path(exp.directory), f"pvtol_{exp.meta['c_name']}"
    exe = Path(out or d / f"harness.{cc.replace('-', '_')}")
    subprocess.run(
        [
            cc,
            *build_flags(exp.meta["precision"]),
            *extra,
            f'-DPVTOL_HEADER="{stem}.h"',
            f"-DPVTOL_PREFIX={exp.meta['prefix']}",
            f"-DPVTOL_NZ={exp.meta['sizes']['z']}",
            f"-I{d}",
            str(HARNESS),
            str(d / f"{stem}.c"),
            "-o",
            str(exe),
            "-lm",
        ],
        check=True,
        capture_output=True,
        text=True,
    )
    return exe


def replay(exe, samples, runner=()):
    """The harness's replay: per sample (u, observer state, signals) as floats, and the raw lines (hex)."""
    text = subprocess.run(
        [*runner, str(exe), "replay"], input=samples, check=True, capture_output=True, text=True
    ).stdout
    lines = text.splitlines()
    return np.array([[float.fromhex(v) for v in ln.split()] for ln in lines]), lines


def step_time(exe, samples, passes=301, repeats=3):
    """(median ns per step over ``passes`` passes of the recorded samples, least, sizes) of the harness: the median
    of ``repeats`` processes' medians."""
    runs = [
        subprocess.run(
            [str(exe), "time", str(passes)], input=samples, check=True, capture_output=True, text=True
        ).stdout.split()
        for _ in range(repeats)
    ]
    med = statistics.median(float(r[0]) for r in runs)
    least = min(float(r[1]) for r in runs)
    sizes = dict(zip(("state", "controller", "params", "output"), (int(v) for v in runs[0][3:7])))
    return med, least, sizes


def instructions_per_step(exe, samples, n_samples, tmp):
    """Instructions of one step (callgrind: three passes less one, over the samples); None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    counts = []
    for passes in (1, 3):
        cg = Path(tmp) / f"flight.{passes}.cg"
        proc = subprocess.run(
            ["valgrind", "--tool=callgrind", f"--callgrind-out-file={cg}", str(exe), "time", str(passes)],
            input=samples,
            capture_output=True,
            text=True,
        )
        if proc.returncode != 0:
            return None
        counts.append(
            int([ln for ln in cg.read_text().splitlines() if ln.startswith(("summary:", "totals:"))][-1].split()[1])
        )
    return (counts[1] - counts[0]) / (2 * n_samples)


def m4_cost(tmp):
    """The Cortex-M4F build of the single-precision export: object sizes, stacks, structs; None without the tools."""
    if missing(M4_CC, M4_SIZE):
        return None
    exp = export(Path(tmp) / "m4", "single")
    cost = object_cost(exp, M4_CC, M4_SIZE, M4_FLAGS)
    cost["structs"] = struct_sizes(exp, M4_CC, M4_FLAGS)
    cost["compiler"] = subprocess.run([M4_CC, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    return cost


def aarch64_replay(tmp, record=None):
    """The double-precision replay on aarch64 (qemu-user) and natively: {'samples', 'equal_to_native',
    'equal_to_simulate'}; None without the tools. Bit for bit: both builds at -ffp-contract=off (no FMA
    contraction, which aarch64's gcc does by default) and without -ffast-math."""
    if missing(A64_CC, QEMU):
        return None
    exp = export(Path(tmp) / "a64", "double")
    t, z, xo, signals = record or recorded_run()
    samples = samples_text(t, z)
    native, native_lines = replay(build_harness(exp), samples)
    a64, a64_lines = replay(build_harness(exp, A64_CC, ("-static",)), samples, (QEMU, "-L", A64_SYSROOT))
    n_o = exp.meta["sizes"]["xo"]
    sim = np.hstack([xo, np.column_stack([signals[n] for n in exp.meta["signal_names"]])])
    return {
        "samples": len(t),
        "equal_to_native": a64_lines == native_lines,
        "equal_to_simulate": bool(np.array_equal(native[:, 2:], sim)),
        "n_values": int(native[:, 2 : 2 + n_o].size + native[:, 2 + n_o :].size),
        "max_abs_difference": float(np.abs(a64 - native).max()),
    }


def cost(tmp=None):
    """make bench's figures of the exported adrc (see the module docstring)."""
    out = {}
    with tempfile.TemporaryDirectory() as scratch:
        tmp = Path(tmp or scratch)
        t, z, _, _ = recorded_run()
        samples = samples_text(t, z)
        for precision in ("double", "single"):
            exp = export(tmp / precision, precision)
            exe = build_harness(exp)
            med, least, sizes = step_time(exe, samples)
            c = object_cost(exp)
            out[precision] = {
                "step_ns": med,
                "step_ns_least": least,
                "structs": sizes,
                "text": c["text"],
                "data": c["data"],
                "bss": c["bss"],
                "stack": c["stack"],
                "instructions_per_step": instructions_per_step(exe, samples, len(t), tmp),
            }
            out["operations"] = exp.meta["operations"]
        zoh = object_cost(export(tmp / "zoh", "double", discretization="zoh"))
        out["zoh"] = {"text": zoh["text"], "stack": zoh["stack"]}
        # every controller choice of issue 32 on: the applied input through the controller's limits and lag
        # model, the measured start, the current estimator (double precision)
        exp = export(tmp / "every_choice", "double", **EVERY_CHOICE)
        med, least, sizes = step_time(build_harness(exp), samples)
        c = object_cost(exp)
        out["every_choice"] = {"step_ns": med, "step_ns_least": least, "structs": sizes, "stack": c["stack"]}
        out["samples"] = len(t)
        out["cortex_m4f"] = m4_cost(tmp)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--cross", action="store_true", help="the Cortex-M4F build and the aarch64 replay (make flight-cross)"
    )
    ap.add_argument("--json", metavar="FILE", help="write the figures as JSON")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        if args.cross:
            fig = {"cortex_m4f": m4_cost(tmp), "aarch64": aarch64_replay(tmp)}
            m4, a64 = fig["cortex_m4f"], fig["aarch64"]
            if m4 is None:
                print(f"flight-cross: Cortex-M4F skipped: {missing(M4_CC, M4_SIZE)}")
            else:
                print(
                    f"flight-cross: Cortex-M4F ({m4['compiler']}), {CONTROLLER}, single: text {m4['text']} B, "
                    f"data {m4['data']} B, bss {m4['bss']} B; stack of step {m4['stack']['step']} B, of init "
                    f"{m4['stack']['init']} B; sizeof state {m4['structs']['state']} B, controller "
                    f"{m4['structs']['controller']} B"
                )
            if a64 is None:
                print(f"flight-cross: aarch64 skipped: {missing(A64_CC, QEMU)}")
            else:
                print(
                    f"flight-cross: aarch64 under qemu-user, {CONTROLLER}, double, {a64['samples']} samples of "
                    f"the closed loop: bit for bit the x86-64 build: {a64['equal_to_native']}; the x86-64 build "
                    f"bit for bit pvtol.simulate: {a64['equal_to_simulate']}"
                )
                if not (a64["equal_to_native"] and a64["equal_to_simulate"]):
                    print(f"flight-cross: error: the replays differ (max |difference| {a64['max_abs_difference']:.3g})")
                    return 1
        else:
            fig = cost(tmp)
            print(json.dumps(fig, indent=1))
    if args.json:
        Path(args.json).write_text(json.dumps(fig, indent=1) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
