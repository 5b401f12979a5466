"""Mutation testing of one core module with mutmut, on a copy of the repository.

    .venv/bin/python bench/mutation.py mano/forward            # the module's default tests
    .venv/bin/python bench/mutation.py geometry/sampling --tests tests/test_geometry_sampling.py
    .venv/bin/python bench/mutation.py mano/forward --functions rodrigues,mano_forward
    .venv/bin/python bench/mutation.py datasets/dexycb/splits --functions SplitIndex.ref
    .venv/bin/python bench/mutation.py --list                  # modules and their default tests

mutmut (>= 3.10, the dev extra) writes its mutants into the working directory it runs in. This
script never runs it in the checkout: it copies `sdfprep/`, `cli/`, `tests/` and
`pyproject.toml` into a fresh directory (default under the system temporary directory, kept
for `mutmut show` / `mutmut results` afterwards), writes that copy's `[tool.mutmut]` for the
one module (the base settings from this repository's `[tool.mutmut]`, `only_mutate` = the
module, the test selection = its test files), runs `mutmut run` there, single-process
(`--max-children 1`, under `nice`), runs the survivors a second time against every selected
test (mutmut only runs the tests during which the mutated function ran, which misses tests
that read a module-scoped fixture computed during an earlier test), and prints the score:
mutants generated, killed, timed out, survived, no tests (counted as survivors), and
(killed + timed out) / (generated - equivalent).

Survivors judged equivalent (bench/mutation_equivalents.py: function, mutated line, why; also
in docs/testing.md) are matched by their mutated text and left out of the score, which is over
non-equivalent mutants; `--equivalent NAME,...` adds names for one run.

Exit status: 0 when the score is at least `--min-score` (default 0, i.e. report only).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

try:
    import tomllib
except ModuleNotFoundError:  # Python 3.10
    import tomli as tomllib

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutation_equivalents import EQUIVALENT  # noqa: E402

REPO = Path(__file__).resolve().parents[1]

# module (path under sdfprep/, without .py) -> the tests that protect it. Chosen so one mutant
# runs in seconds: mutmut runs only the tests that executed the mutated function.
MODULES: dict[str, list[str]] = {
    "store/shard": ["tests/test_shard_codec.py",
                    "tests/test_build.py::test_positive_block_values_never_store_as_zero"],
    "mano/forward": ["tests/test_mano.py"],
    "mano/topology": ["tests/test_mano.py", "tests/test_mano_wrist_cap.py"],
    "datasets/dexycb/splits": [
        "tests/test_dexycb_split_files_mutants.py",
        "tests/test_dexycb_splits.py",
        "tests/hostile/test_yaml.py",
        "tests/hostile/test_dexycb_names.py",
    ],
    "geometry/sampling": ["tests/test_geometry_sampling.py"],
    "geometry/contact": ["tests/test_geometry_contact.py"],
    "geometry/double_sided": ["tests/test_geometry_double_sided.py"],
    "geometry/signed": ["tests/test_geometry_signed.py", "tests/test_geometry_signed_mutants.py"],
    "geometry/winding": ["tests/test_geometry_winding_mutants.py", "tests/test_geometry_signed.py"],
    "geometry/distance": [
        "tests/test_geometry_distance_mutants.py",
        "tests/test_geometry_properties.py",
        "tests/test_geometry_twins.py::test_distances_on_slivers_are_exact",
        "tests/test_geometry_twins.py::test_float32_search_is_not_enough_on_slivers",
    ],
    "geometry/twins": ["tests/test_geometry_twins.py", "tests/test_geometry_twins_mutants.py"],
    "filters": ["tests/test_filters.py"],
    "geometry/mesh": ["tests/test_geometry_mesh_mutants.py"],
}

# Functions mutated by default where the whole module is not (the shard module holds the
# writer too; issue 17 asks for the encoding of points and the block-row checks).
FUNCTIONS: dict[str, list[str]] = {
    "store/shard": ["encode_points", "decode_points", "keep_positive_sign", "validate_block_rows"],
}

# Survivors judged equivalent live in bench/mutation_equivalents.py: (function, the mutated
# line as `mutmut show` prints it, why), matched by text so they survive renumbering.


def mutmut_config(module: str, tests: list[str]) -> dict:
    base = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"].get("mutmut", {})
    cfg = dict(base)
    cfg["source_paths"] = ["sdfprep"]
    cfg["only_mutate"] = [f"sdfprep/{module}.py"]
    cfg["pytest_add_cli_args_test_selection"] = list(tests)
    return cfg


def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (int, float)):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    raise TypeError(v)


def write_copy(work: Path, cfg: dict) -> None:
    for name in ("sdfprep", "cli", "tests"):
        shutil.copytree(
            REPO / name, work / name, ignore=shutil.ignore_patterns("__pycache__", "*.pyc")
        )
    text = (REPO / "pyproject.toml").read_text()
    # drop this repository's [tool.mutmut] table, append the module's
    text = re.sub(r"(?ms)^\[tool\.mutmut\]\n.*?(?=^\[|\Z)", "", text)
    text += "\n[tool.mutmut]\n" + "".join(f"{k} = {toml_value(v)}\n" for k, v in cfg.items())
    (work / "pyproject.toml").write_text(text)


def mutmut_bin() -> str:
    exe = Path(sys.executable).with_name("mutmut")
    if not exe.exists():
        sys.exit("mutmut is not installed: pip install -e '.[dev]'")
    return str(exe)


def read_results(work: Path, env: dict) -> dict[str, str]:
    """mutant name -> status, as `mutmut results --all true` prints them."""
    out = subprocess.run([mutmut_bin(), "results", "--all", "true"], cwd=work, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True).stdout
    return dict(m.groups() for m in re.finditer(r"(?m)^\s+(\S+__mutmut_\d+): (.+?)\s*$", out))


def mangled(function: str) -> str:
    """mutmut's name of a function (``f``) or method (``Class.method``) of a module."""
    if "." in function:
        cls, meth = function.split(".")
        return f"x\u01c1{cls}\u01c1{meth}"
    return f"x_{function}"


def widen_test_selection(work: Path, mutants: list[str]) -> None:
    """In mutmut's stats file, let the functions of `mutants` be covered by every test."""
    path = work / "mutants" / "mutmut-stats.json"
    stats = json.loads(path.read_text())
    every = sorted(stats["duration_by_test"])
    for name in mutants:
        stats["tests_by_mangled_function_name"][name.split("__mutmut_")[0]] = every
    path.write_text(json.dumps(stats))


def mutant_diff(work: Path, env: dict, name: str) -> list[str]:
    """The changed lines of one mutant (`mutmut show`), '-' original, '+' mutated."""
    out = subprocess.run([mutmut_bin(), "show", name], cwd=work, env=env,
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True).stdout
    return [ln for ln in out.splitlines() if ln[:1] in "+-" and ln[1:2] not in "+-"]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    ap.add_argument("module", nargs="?", help="e.g. mano/forward, geometry/sampling, store/shard")
    ap.add_argument("--tests", nargs="+", help="test files or node ids (default: the module's)")
    ap.add_argument("--functions",
                    help="comma-separated functions or Class.methods to mutate (default: all)")
    ap.add_argument("--work", type=Path, help="working copy (default: a new temporary directory)")
    ap.add_argument("--equivalent", default="", help="comma-separated equivalent mutant names")
    ap.add_argument("--min-score", type=float, default=0.0, help="exit 1 below this score (%%)")
    ap.add_argument("--show-survivors", action="store_true", help="print each survivor's diff")
    ap.add_argument("--list", action="store_true", help="list the modules and their tests")
    ap.add_argument("--equivalents-markdown", action="store_true",
                    help="print the equivalent mutants as docs/testing.md lists them")
    ap.add_argument("--single-pass", action="store_true",
                    help="skip the second pass of the survivors against every selected test")
    ap.add_argument("--no-run", action="store_true",
                    help="report an earlier run in --work again (after editing the equivalents)")
    ap.add_argument("--markdown", action="store_true", help="also print the docs table's row")
    args = ap.parse_args()

    if args.equivalents_markdown:  # the list in docs/testing.md
        for module, entries in EQUIVALENT.items():
            print(f"**`sdfprep/{module}.py`** ({len(entries)})\n")
            for func, line, why in entries:
                line = line.replace("|", "\\|")
                print(f"- `{func}`: `{line}`: {why}")
            print()
        return 0
    if args.list or not args.module:
        for m, t in MODULES.items():
            print(f"{m:26s} {' '.join(t)}")
        return 0
    module = args.module.removeprefix("sdfprep/").removesuffix(".py")
    if not (REPO / "sdfprep" / f"{module}.py").exists():
        sys.exit(f"no module sdfprep/{module}.py")
    tests = args.tests or MODULES.get(module)
    if not tests:
        sys.exit(f"no default tests for {module}: pass --tests")
    functions = args.functions.split(",") if args.functions else FUNCTIONS.get(module, [])

    work = args.work or Path(tempfile.mkdtemp(prefix=f"sdfprep-mut-{module.replace('/', '-')}-"))
    if work.resolve().is_relative_to(REPO):
        sys.exit("the working copy must be outside the repository")
    if args.no_run and not (work / "mutants").is_dir():
        sys.exit(f"--no-run: no earlier run in {work}")
    if not args.no_run:
        if work.exists() and any(work.iterdir()):
            shutil.rmtree(work)
        work.mkdir(parents=True, exist_ok=True)
        write_copy(work, mutmut_config(module, tests))

    dotted = "sdfprep." + module.replace("/", ".")
    patterns = [f"{dotted}.{mangled(f)}__mutmut_*" for f in functions]
    cmd = ["nice", "-n", "15", mutmut_bin(), "run", "--max-children", "1", *patterns]
    env = dict(os.environ, PYTHONDONTWRITEBYTECODE="1", OMP_NUM_THREADS="1")
    print(f"working copy: {work}\n$ {' '.join(cmd)}", flush=True)
    t0 = time.monotonic()
    if not args.no_run:
        proc = subprocess.run(cmd, cwd=work, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.STDOUT, text=True)
        (work / "mutmut-run.log").write_text(proc.stdout)
        # mutmut runs, for a mutant, only the tests during which the mutated function ran;
        # a test reading a module- or session-scoped fixture computed during another test is
        # missed (tests/test_geometry_sampling.py's `samples`). Second pass: each survivor
        # again, against every selected test.
        survivors = [k for k, v in read_results(work, env).items()
                     if v in ("survived", "no tests")
                     and (not functions or any(f".{mangled(f)}__mutmut_" in k for f in functions))]
        if survivors and not args.single_pass:
            widen_test_selection(work, survivors)
            print(f"second pass: {len(survivors)} survivors against every selected test",
                  flush=True)
            proc = subprocess.run(cmd[:7] + survivors, cwd=work, env=env, stdout=subprocess.PIPE,
                                  stderr=subprocess.STDOUT, text=True)
            (work / "mutmut-run-2.log").write_text(proc.stdout)
    elapsed = time.monotonic() - t0
    results = read_results(work, env)
    results_diff: dict[str, list[str]] = {}
    if functions:
        results = {k: v for k, v in results.items()
                   if any(f".{mangled(f)}__mutmut_" in k for f in functions)}
    if not results or all(v == "not checked" for v in results.values()):
        print((work / "mutmut-run.log").read_text()[-4000:])
        sys.exit("mutmut checked no mutant (the clean run failed?): log in mutmut-run.log")

    equivalent = {e for e in args.equivalent.split(",") if e}
    why: dict[str, str] = {}
    known = EQUIVALENT.get(module, [])
    for name in sorted(k for k, v in results.items() if v in ("survived", "no tests")):
        diff = mutant_diff(work, env, name)
        results_diff[name] = diff
        func = name.rsplit(".", 1)[-1].split("__mutmut_")[0]
        if func.startswith("x_"):
            func = func[2:]
        else:  # x<sep>Class<sep>method
            func = func[1:].strip("\u01c1").replace("\u01c1", ".")
        added = [ln[1:].strip() for ln in diff if ln.startswith("+")]
        for efunc, eline, reason in known:
            if efunc == func and " ".join(added) == eline:
                equivalent.add(name)
                why[name] = reason
                break
    counts: dict[str, int] = {}
    for status in results.values():
        counts[status] = counts.get(status, 0) + 1
    # a mutant no test runs is a survivor too (mutmut's "no tests")
    survivors = sorted(k for k, v in results.items() if v in ("survived", "no tests"))
    other = sorted(k for k, v in results.items() if v not in ("killed", "survived", "no tests"))
    # a mutant that hangs or crashes the tests is detected too (reported separately)
    killed = sum(counts.get(k, 0) for k in ("killed", "timeout", "segfault"))
    no_tests = counts.get("no tests", 0)
    eq = len([s for s in survivors if s in equivalent])
    denominator = len(results) - eq
    score = 100.0 * killed / denominator if denominator else 100.0

    print(f"\nsdfprep/{module}.py ({elapsed:.0f} s; tests: {' '.join(tests)})")
    print(f"  generated {len(results)}, killed {counts.get('killed', 0)}, timeout"
          f" {counts.get('timeout', 0)}, survived {counts.get('survived', 0)}, no tests {no_tests}"
          f" ({eq} of the survivors equivalent)")
    for status, n in sorted(counts.items()):
        if status not in ("killed", "survived", "timeout", "no tests"):
            print(f"  {status}: {n}")
    print(f"  score {score:.1f} % ({killed} / {denominator} non-equivalent mutants killed or"
          " timed out)")
    for name in survivors:
        mark = ""
        if name in equivalent:
            mark = f" (equivalent: {why.get(name, 'named on the command line')})"
        print(f"  {results[name]}: {name}{mark}")
        if args.show_survivors and name not in equivalent:
            print("      " + "\n      ".join(results_diff[name]))
    if args.markdown:
        print(f"\n| `sdfprep/{module}.py` | {len(results)} | {counts.get('killed', 0)} |"
              f" {counts.get('survived', 0) + no_tests} | {counts.get('timeout', 0)} | {eq} |"
              f" {score:.1f} % |")
    for name in other:
        print(f"  {results[name]}: {name}")
    print(f"working copy kept: {work} (mutmut show NAME there; delete when done)")
    return 0 if score >= args.min_score else 1


if __name__ == "__main__":
    sys.exit(main())
