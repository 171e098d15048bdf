"""python -m derive: regenerate generated/ from derive/assumptions.toml and derive/design.toml.

sympy's common-subexpression elimination and some of its set iterations
follow Python's string hashing; the generator therefore always runs with
PYTHONHASHSEED=0 (it re-executes itself if needed), so that the output is
byte-identical whatever the caller's environment.
"""

import argparse
import os
import sys
import time
from pathlib import Path

from pvtol.contract.assumptions import DEFAULT_ASSUMPTIONS, DEFAULT_DESIGN, AssumptionsError

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if os.environ.get("PYTHONHASHSEED") != "0":
        env = dict(os.environ, PYTHONHASHSEED="0")
        # the same package name it was started as: derive in the checkout, pvtol.derive installed
        os.execve(sys.executable, [sys.executable, "-m", __spec__.parent, *argv], env)
    ap = argparse.ArgumentParser(prog=f"python -m {__spec__.parent}", description=__doc__.splitlines()[0])
    ap.add_argument("--assumptions", default=str(DEFAULT_ASSUMPTIONS), help="assumptions TOML file")
    ap.add_argument("--design", default=str(DEFAULT_DESIGN), help="design TOML file (gains, scenario)")
    ap.add_argument("--out", default=str(ROOT / "generated"), help="output directory")
    args = ap.parse_args(argv)
    from . import pipeline

    t0 = time.perf_counter()
    try:
        files = pipeline.run(args.assumptions, args.design, args.out)
    except AssumptionsError as exc:
        print(f"derive: error: {exc}", file=sys.stderr)
        print("derive: generated/ left unchanged", file=sys.stderr)
        return 2
    print(f"derive: wrote {len(files)} files to {args.out} in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
