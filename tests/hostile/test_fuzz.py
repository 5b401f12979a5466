"""Mutated real-structure pickles and YAML files (issue 12): no crash, no hang, no blow-up.

Each loader starts from a valid file in the real format, written by the synthetic generators
(an ObMan meta pickle, a ShapeNet ``model_normalized.pkl`` cache, a MANO model pickle in the
official chumpy layout, a DexYCB ``meta.yml`` and a ``calibration/mano_*/mano.yml``).
Hypothesis then edits it: pickles opcode by opcode (flip a byte of an opcode or its length
field, delete, duplicate, truncate, insert or substitute dangerous opcodes: other globals,
REDUCE, BUILD, NEWOBJ, memo references, huge LONG / BINBYTES8 / FRAME lengths), YAML byte by
byte and line by line (aliases, ``!!python/object`` and other tags, deep nesting, huge
scalars). The property, for every example:

* the loader returns or raises an :class:`~sdfprep.errors.SdfprepError` subclass, nothing
  else (no KeyError, struct.error, RecursionError or MemoryError escaping);
* within the profile's deadline (a few hundred ms; the loaders take ~1-10 ms);
* with a bounded peak of traced memory (tracemalloc sees Python objects and numpy buffers).

The profile is fixed (``derandomize=True``, no example database), so CI runs the same
examples every time. The worst cases that the in-process bounds cannot survive (a hang in C,
an allocation of gigabytes) run in a subprocess under ``RLIMIT_AS`` and a timeout
(``test_worst_cases_in_a_bounded_subprocess``). Inputs the fuzzing found to crash a loader
are kept below as explicit regression tests.
"""

from __future__ import annotations

import dataclasses
import json
import os
import pickle
import pickletools
import struct
import subprocess
import sys
import textwrap
import tracemalloc
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
from sdfprep.datasets.dexycb.splits import SUBJECTS, load_yaml, read_sequence_meta
from sdfprep.datasets.obman import ObManReader
from sdfprep.datasets.shapenet import read_model_cache
from sdfprep.errors import DatasetError, ModelFileError, SdfprepError
from sdfprep.mano import load_mano
from sdfprep.synthetic.mano import synthetic_pickle_bytes

from . import hostile_files as hf
from .hostile_files import G, I

settings.register_profile(
    "sdfprep-fuzz", derandomize=True, database=None, max_examples=400, deadline=600,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large,
                           HealthCheck.filter_too_much], print_blob=True)
FUZZ = settings.get_profile("sdfprep-fuzz")

#: Peak traced memory a loader may use: a few copies of the file (the bytes read, the
#: arrays made from them, float64 conversions) plus a fixed allowance (MiB of small objects).
MEMORY_PER_FILE_BYTE = 12
MEMORY_FIXED = 48 << 20


def run_bounded(load, file_bytes: int):
    """Call ``load()``: it may return or raise SdfprepError; anything else propagates. The
    traced peak must stay under the bound."""
    tracemalloc.start()
    try:
        try:
            load()
        except SdfprepError:
            pass
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    bound = MEMORY_FIXED + MEMORY_PER_FILE_BYTE * file_bytes
    assert peak <= bound, f"peak traced memory {peak >> 20} MiB > {bound >> 20} MiB"


# ============================================================================ seed files
@pytest.fixture(scope="module")
def seeds(tmp_path_factory):
    """One valid file of each format (and the trees the loaders read them from)."""
    from sdfprep.synthetic.dexycb import write_synthetic_dexycb
    from sdfprep.synthetic.obman import write_synthetic_obman

    base = tmp_path_factory.mktemp("fuzz")
    obman = write_synthetic_obman(base / "obman", n_samples=1, split="train", seed=0)
    dex = write_synthetic_dexycb(base / "dexycb", frames_per_sequence=1, subjects=1,
                                 sequences=1)
    subject = SUBJECTS[0]
    sequence = dex.sequences[subject][0]
    info = dex.seq_info[(subject, sequence)]
    sid = obman.ids[0]
    meta_pkl = obman.obman_root / obman.split / "meta" / f"{sid}.pkl"
    remote = obman.models["remote"]  # the smallest cache (654 bytes): edits hit structure
    cache = Path(obman.shapenet_root) / remote.class_id / remote.model_id / "models" \
        / "model_normalized.pkl"
    cache_dir = base / "cache"
    cache_dir.mkdir()
    mano_dir = base / "mano"
    mano_dir.mkdir()
    out = {
        "obman": obman, "obman_id": sid, "meta_pkl": meta_pkl,
        "meta_bytes": meta_pkl.read_bytes(),
        "cache_path": cache_dir / "model_normalized.pkl", "cache_bytes": cache.read_bytes(),
        "mano_path": mano_dir / "MANO_RIGHT.pkl",
        "mano_bytes": synthetic_pickle_bytes("right", chumpy_format=True),
        "dex": dex, "subject": subject, "sequence": sequence,
        "meta_yml": Path(dex.root) / subject / sequence / "meta.yml",
        "calib": info.mano_calib,
        "mano_yml": Path(dex.root) / "calibration" / f"mano_{info.mano_calib}" / "mano.yml",
    }
    for key in ("meta_yml", "mano_yml"):
        out[f"{key}_bytes"] = out[key].read_bytes()
    return Seeds(out)


class Seeds(dict):
    """The seed files and trees (a short repr keeps falsifying examples readable)."""

    def __repr__(self):
        return "<seed files>"


@pytest.fixture(scope="module")
def obman_reader(seeds):
    seeds["meta_pkl"].write_bytes(seeds["meta_bytes"])  # another test may have damaged it
    reader = ObManReader(seeds["obman"].config())
    reader.load(seeds["obman_id"], with_image=False)  # MANO and the object model cached
    return reader


# ============================================================================ pickle edits
def sg(module: str, name: str) -> bytes:
    """STACK_GLOBAL of (module, name)."""
    m, n = module.encode(), name.encode()
    return (pickle.SHORT_BINUNICODE + bytes([len(m)]) + m + pickle.SHORT_BINUNICODE
            + bytes([len(n)]) + n + pickle.STACK_GLOBAL)


#: Opcodes an attacker would splice in: other globals (GLOBAL and STACK_GLOBAL), calls and
#: state (REDUCE, BUILD, NEWOBJ), memo traffic, containers, and huge declared lengths.
DANGEROUS_OPS = [
    G("os", "system"), G("builtins", "eval"), G("__builtin__", "getattr"),
    sg("os", "system"), sg("subprocess", "Popen"), sg("numpy", "ndarray"),
    G("numpy", "ndarray"), G("numpy.core.multiarray", "_reconstruct"),
    G("numpy.core.multiarray", "scalar"), G("numpy", "dtype"), G("numpy.dtypes", "ObjectDType"),
    G("numpy.dtypes", "VoidDType"), G("__builtin__", "bytearray"), G("builtins", "bytes"),
    G("__builtin__", "set"), G("builtins", "frozenset"), G("builtins", "dict"),
    G("builtins", "str"), G("copy_reg", "_reconstructor"), G("_codecs", "encode"),
    G("chumpy.ch", "Ch"), G("chumpy.reordering", "Select"), G("scipy.sparse.csc", "csc_matrix"),
    pickle.REDUCE, pickle.BUILD, pickle.NEWOBJ, pickle.NEWOBJ_EX, pickle.OBJ, pickle.INST,
    pickle.MARK, pickle.POP, pickle.POP_MARK, pickle.DUP, pickle.STOP, pickle.EMPTY_DICT,
    pickle.EMPTY_LIST, pickle.EMPTY_TUPLE, pickle.EMPTY_SET, pickle.FROZENSET, pickle.TUPLE,
    pickle.TUPLE1, pickle.TUPLE2, pickle.TUPLE3, pickle.APPEND, pickle.APPENDS, pickle.SETITEM,
    pickle.SETITEMS, pickle.ADDITEMS, pickle.MEMOIZE, pickle.NONE,
    pickle.BINGET + b"\x00", pickle.BINGET + b"\x05", pickle.LONG_BINGET + b"\xff\xff\xff\x7f",
    pickle.BINPUT + b"\x00", pickle.LONG_BINPUT + b"\x00\x00\x00\x40",
    pickle.LONG4 + struct.pack("<i", 2**31 - 1), pickle.LONG1 + b"\xff",
    pickle.BINBYTES8 + struct.pack("<Q", 2**62), pickle.BINUNICODE8 + struct.pack("<Q", 2**40),
    pickle.BYTEARRAY8 + struct.pack("<Q", 2**40), pickle.FRAME + struct.pack("<Q", 2**62),
    pickle.BINSTRING + struct.pack("<i", 2**31 - 1), pickle.BINBYTES + b"\xff\xff\xff\x7f",
    I(2**31 - 1), I(-1), pickle.BININT1 + b"\x00", pickle.LONG + b"9" * 5000 + b"L\n",
    # a huge shape: (2**31 - 1, 2**31 - 1)
    pickle.MARK + I(2**31 - 1) + I(2**31 - 1) + pickle.TUPLE,
    pickle.SHORT_BINSTRING + b"\x0bS2000000000", pickle.SHORT_BINUNICODE + b"\x02|O",
    pickle.PROTO + b"\x05", pickle.PERSID + b"0\n", pickle.EXT1 + b"\x01",
]


@st.composite
def pickle_edits(draw):
    """One dangerous opcode spliced in (inserted or substituted) or a truncation, then 0-3
    more edits of the pickle split at its opcodes (indices taken modulo the current count)."""
    idx = st.integers(0, 10**6)
    snippet = st.one_of(st.sampled_from(DANGEROUS_OPS), st.binary(min_size=1, max_size=9))
    edit = st.one_of(
        st.tuples(st.just("flip"), idx, st.integers(0, 15), st.integers(1, 255)),
        st.tuples(st.just("delete"), idx),
        st.tuples(st.just("dup"), idx),
        st.tuples(st.just("insert"), idx, snippet),
        st.tuples(st.just("replace"), idx, st.sampled_from(DANGEROUS_OPS)),
        st.tuples(st.just("truncate"), idx, st.integers(0, 15)),
    )
    first = draw(st.one_of(
        st.tuples(st.sampled_from(["insert", "replace"]), idx, st.sampled_from(DANGEROUS_OPS)),
        st.tuples(st.just("truncate"), idx, st.integers(0, 15))))
    return [first] + draw(st.lists(edit, max_size=3))


def op_chunks(data: bytes) -> list[bytes]:
    """The pickle cut at every opcode (an opcode with its argument per chunk)."""
    pos = [p for _, _, p in pickletools.genops(data)] + [len(data)]
    return [data[a:b] for a, b in zip(pos, pos[1:], strict=False)]


def apply_pickle_edits(chunks: list[bytes], edits) -> bytes:
    chunks = list(chunks)
    for e in edits:
        kind, i = e[0], e[1] % (len(chunks) + 1)
        if kind == "insert":
            chunks.insert(i, e[2])
            continue
        if not chunks:
            continue
        i = min(i, len(chunks) - 1)
        if not chunks[i] and kind in ("flip", "truncate"):
            continue
        if kind == "flip":
            c = bytearray(chunks[i])
            k = e[2] % len(c)
            c[k] ^= e[3]
            chunks[i] = bytes(c)
        elif kind == "delete":
            del chunks[i]
        elif kind == "dup":
            chunks.insert(i, chunks[i])
        elif kind == "replace":
            chunks[i] = e[2]
        elif kind == "truncate":
            chunks = chunks[:i] + [chunks[i][:e[2] % len(chunks[i])]]
    return b"".join(chunks)


# ============================================================================ YAML edits
DANGEROUS_YAML = [
    "&a ", "*a", "*undefined", "<<: *a\n", "a: &a [1, 2]\nb: *a\n", "!!python/object:os.system ",
    "!!python/object/apply:os.system [ls]\n", "!!python/name:os.system ", "!!python/tuple ",
    "!!python/tuple [[[[[[[[[[1]]]]]]]]]]", "!!binary ", "!!int ", "!!int ''", "!!float ",
    "!!bool ", "!!bool maybe", "!!timestamp ", "!!timestamp x", "!!set ", "!!omap ",
    "!!pairs ", "!!str ", "!!map ", "!!seq ", "!!null ", "!custom ", "!<tag:x> ", "2020-13-45",
    "2001-12-14t21:59:43.10-25:00", ".inf", "-.inf", ".nan", "0x" + "f" * 64, "0b",
    "1:2:3:4", "190:20:30", "1:" * 100_000 + "1", "9" * 5000, "x" * 200_000, "[" * 200,
    "{a: " * 60, "- " * 400 + "x\n", "? [1, 2]\n: x\n", "? {a: 1}\n: x\n", "%YAML 1.1\n---\n",
    "--- \n", "...\n", "\t", "\x00", "\ufeff", "'unterminated", '"\\x', '"\\U0010ffff"',
    "a: &a [1,1,1]\nb: &b [*a,*a,*a]\nc: &c [*b,*b,*b]\nd: [*c,*c,*c]\n", "[]", "{}", "~",
    "-1", "1e400", "-" + "9" * 4000, "null", "num_frames: .inf\n", "betas: [1e400]\n",
]


@st.composite
def yaml_edits(draw):
    """One dangerous snippet (as a value, a line or anywhere), then 0-3 more edits."""
    idx = st.integers(0, 10**6)
    snippet = st.one_of(st.sampled_from(DANGEROUS_YAML), st.text(max_size=8),
                        st.binary(min_size=1, max_size=6).map(lambda b: b.decode("latin-1")))
    edit = st.one_of(
        st.tuples(st.just("flip"), idx, st.integers(1, 255)),
        st.tuples(st.just("delete"), idx, st.integers(1, 8)),
        st.tuples(st.just("insert"), idx, snippet),
        st.tuples(st.just("line"), idx, snippet),
        st.tuples(st.just("value"), idx, snippet),
        st.tuples(st.just("truncate"), idx),
    )
    first = draw(st.tuples(st.sampled_from(["value", "line", "insert"]), idx,
                           st.sampled_from(DANGEROUS_YAML)))
    return [first] + draw(st.lists(edit, max_size=3))


def apply_yaml_edits(data: bytes, edits) -> bytes:
    for e in edits:
        kind = e[0]
        if kind == "flip" and data:
            i = e[1] % len(data)
            data = data[:i] + bytes([data[i] ^ e[2]]) + data[i + 1:]
        elif kind == "delete" and data:
            i = e[1] % len(data)
            data = data[:i] + data[i + e[2]:]
        elif kind == "insert":
            i = e[1] % (len(data) + 1)
            data = data[:i] + e[2].encode("utf-8", "surrogatepass") + data[i:]
        elif kind in ("line", "value"):
            lines = data.split(b"\n")
            k = e[1] % len(lines)
            s = e[2].encode("utf-8", "surrogatepass")
            if kind == "line":
                lines.insert(k, s)
            else:  # replace the value of a "key: value" line (or append to the line)
                head, sep, _ = lines[k].partition(b": ")
                lines[k] = head + (sep or b": ") + s
            data = b"\n".join(lines)
        elif kind == "truncate":
            data = data[:e[1] % (len(data) + 1)]
    return data


# ============================================================================ the properties
@FUZZ
@given(edits=pickle_edits())
def test_fuzzed_obman_meta_pickle(seeds, obman_reader, edits):
    data = apply_pickle_edits(op_chunks(seeds["meta_bytes"]), edits)
    seeds["meta_pkl"].write_bytes(data)
    run_bounded(lambda: obman_reader.load(seeds["obman_id"], with_image=False), len(data))


@FUZZ
@given(edits=pickle_edits())
def test_fuzzed_shapenet_cache_pickle(seeds, edits):
    data = apply_pickle_edits(op_chunks(seeds["cache_bytes"]), edits)
    path = seeds["cache_path"]
    path.write_bytes(data)
    run_bounded(lambda: read_model_cache(str(path)), len(data))


@pytest.fixture(scope="module")
def mano_chunks(seeds):
    return op_chunks(seeds["mano_bytes"])


@settings(FUZZ, max_examples=400)
@given(edits=pickle_edits())
def test_fuzzed_mano_model_pickle(seeds, mano_chunks, edits):
    data = apply_pickle_edits(mano_chunks, edits)
    path = seeds["mano_path"]
    path.write_bytes(data)
    run_bounded(lambda: load_mano(path, side="right"), len(data))


@settings(FUZZ, max_examples=250)
@given(edits=yaml_edits())
def test_fuzzed_dexycb_meta_yml(seeds, edits):
    path = seeds["meta_yml"]
    data = apply_yaml_edits(seeds["meta_yml_bytes"], edits)
    path.write_bytes(data)
    root = seeds["dex"].root
    run_bounded(lambda: read_sequence_meta(root, seeds["subject"], seeds["sequence"]),
                len(data))


@settings(FUZZ, max_examples=250)
@given(edits=yaml_edits())
def test_fuzzed_dexycb_mano_calibration_yml(seeds, edits):
    path = seeds["mano_yml"]
    data = apply_yaml_edits(seeds["mano_yml_bytes"], edits)
    path.write_bytes(data)
    dex = seeds["dex"]
    config = DexYCBConfig(dex.root, dex.mano_root, strict=False)
    run_bounded(lambda: DexYCBReader(config).betas(seeds["calib"]), len(data))


# ============================================================================ worst cases
#: Address space of the subprocess (bytes): the interpreter with numpy, scipy and the readers
#: maps ~220 MB; a load of a real-size file needs tens of MB more. Every attack below asks for
#: at least 1.5 GB (most for tens of GB or TB).
WORST_CASE_RLIMIT_AS = 1 << 30
#: Wall time of one worst case (seconds): the refusals take milliseconds after a ~1 s start;
#: the attacks ran for minutes to hours (2**40 hash steps).
WORST_CASE_TIMEOUT = 20
#: Peak resident memory of the subprocess (MiB): ~70 at start.
WORST_CASE_MAX_RSS_MB = 256

CHILD = textwrap.dedent('''
    import json, resource, sys, time
    spec = json.loads(sys.argv[1])
    resource.setrlimit(resource.RLIMIT_AS, (spec["limit"], spec["limit"]))
    from sdfprep.errors import SdfprepError

    def load():
        kind, path, args = spec["kind"], spec["path"], spec["args"]
        if kind == "shapenet":
            from sdfprep.datasets.shapenet import read_model_cache
            return read_model_cache(path)
        if kind == "mano":
            from sdfprep.mano import load_mano
            return load_mano(path, side="right")
        if kind == "obman":
            from sdfprep.datasets.obman import ObManConfig, ObManReader
            return ObManReader(ObManConfig(**args["config"])).load(args["id"], with_image=False)
        if kind == "meta_yml":
            from sdfprep.datasets.dexycb.splits import read_sequence_meta
            return read_sequence_meta(*args)
        if kind == "mano_yml":
            from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader
            return DexYCBReader(DexYCBConfig(args[0], args[1], strict=False)).betas(args[2])
        raise SystemExit(f"unknown loader {kind}")

    t = time.perf_counter()
    try:
        load()
        out = {"outcome": "returned"}
    except SdfprepError as exc:
        out = {"outcome": "refused", "type": type(exc).__name__, "message": str(exc)[:400]}
    except BaseException as exc:
        out = {"outcome": "escaped", "type": type(exc).__name__, "message": str(exc)[:400]}
    out["seconds"] = time.perf_counter() - t
    with open("/proc/self/status") as fh:  # VmHWM: this image's peak (ru_maxrss keeps the
        hwm = [ln for ln in fh if ln.startswith("VmHWM:")][0]  # forking parent's)
    out["maxrss_mb"] = int(hwm.split()[1]) / 1024
    print(json.dumps(out))
''')


def _obman_meta_with_list_tower(seeds) -> bytes:
    """The real meta pickle with ``verts_3d`` replaced by a shared 30-level list tower (2**30
    floats for np.asarray, 8 GiB)."""
    return hf.append_items(seeds["meta_bytes"], {"verts_3d": hf.list_tower(30)})


#: name -> (loader, file name, writer(seeds) -> bytes or str, error class expected)
WORST_CASES = {
    "ndarray-call": ("shapenet", "model_normalized.pkl", lambda s: hf.ndarray_call(),
                     "DatasetError"),
    "ndarray-newobj": ("shapenet", "model_normalized.pkl", lambda s: hf.ndarray_newobj(),
                       "DatasetError"),
    "reconstruct-shape": ("shapenet", "model_normalized.pkl",
                          lambda s: hf.reconstruct_huge(), "DatasetError"),
    "bytes-of-numpy-int": ("shapenet", "model_normalized.pkl",
                           lambda s: hf.bytes_of_numpy_int(), "DatasetError"),
    "tower-as-dict-key": ("shapenet", "model_normalized.pkl",
                          lambda s: hf.tower_as_dict_key(), "DatasetError"),
    "str-of-tower": ("shapenet", "model_normalized.pkl", lambda s: hf.str_of_tower(),
                     "DatasetError"),
    "frozenset-of-tower": ("shapenet", "model_normalized.pkl",
                           lambda s: hf.frozenset_of_tower(), "DatasetError"),
    "obman-meta-list-tower": ("obman", None, _obman_meta_with_list_tower, "DatasetError"),
    "mano-sparse-shape": ("mano", "MANO_RIGHT.pkl", lambda s: hf.mano_pickle_with_huge_sparse(),
                          "ModelFileError"),
    "mano-npz-member-shape": ("mano", "MANO_RIGHT.npz", lambda s: hf.mano_npz_huge_member(),
                              "ModelFileError"),
    "yaml-sexagesimal-int": ("meta_yml", None, lambda s: hf.yaml_sexagesimal(), "DatasetError"),
    "yaml-alias-expansion": ("mano_yml", None, lambda s: hf.yaml_alias_expansion(),
                             "DatasetError"),
}


@pytest.mark.skipif(sys.platform != "linux", reason="RLIMIT_AS and /proc: Linux")
@pytest.mark.parametrize("case", sorted(WORST_CASES))
def test_worst_cases_in_a_bounded_subprocess(seeds, tmp_path, case):
    """Refused up front: a typed error, not a MemoryError under the limit, in well under the
    timeout, at the start-up's memory. (Before the fixes: MemoryError escaping or converted
    after the fact, hangs of minutes to hours.)"""
    kind, name, write, expected = WORST_CASES[case]
    content = write(seeds)
    args: object = None
    if kind == "obman":
        path = seeds["meta_pkl"]
        args = {"config": dataclasses.asdict(seeds["obman"].config()), "id": seeds["obman_id"]}
    elif kind == "meta_yml":
        path = seeds["meta_yml"]
        args = [str(seeds["dex"].root), seeds["subject"], seeds["sequence"]]
    elif kind == "mano_yml":
        path = seeds["mano_yml"]
        args = [str(seeds["dex"].root), str(seeds["dex"].mano_root), seeds["calib"]]
    else:
        path = tmp_path / name
    try:
        if isinstance(content, str):
            path.write_text(content)
        else:
            path.write_bytes(content)
        spec = {"limit": WORST_CASE_RLIMIT_AS, "kind": kind, "path": str(path), "args": args}
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
               "MKL_NUM_THREADS": "1"}
        try:
            res = subprocess.run([sys.executable, "-c", CHILD, json.dumps(spec)], env=env,
                                 capture_output=True, text=True, timeout=WORST_CASE_TIMEOUT)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{case}: no answer within {WORST_CASE_TIMEOUT} s (a hang)")
    finally:
        if kind == "obman":
            path.write_bytes(seeds["meta_bytes"])
        elif kind in ("meta_yml", "mano_yml"):
            path.write_bytes(seeds[f"{kind}_bytes"])
    assert res.returncode == 0, f"{case}: exit {res.returncode}\n{res.stderr[-3000:]}"
    out = json.loads(res.stdout.strip().splitlines()[-1])
    assert out["outcome"] == "refused", (case, out)
    assert out["type"] == expected, (case, out)
    assert "MemoryError" not in out["message"], (case, out)  # refused, not run out of memory
    assert str(path) in out["message"], (case, out)  # the error names the file
    assert out["seconds"] < 5, (case, out)
    assert out["maxrss_mb"] < WORST_CASE_MAX_RSS_MB, (case, out)


# ============================================================================ regressions
# Inputs that crashed a loader (found by the properties above on the code before the fixes,
# or written by hand while reading what the fuzzing reached), kept as explicit tests.
@pytest.mark.parametrize("value", [
    "2020-13-45",       # ValueError: month must be in 1..12 (an implicit timestamp)
    "!!int ",           # IndexError: the int constructor indexes value[0] of ''
    "!!float ",         # IndexError, as !!int
    "!!bool maybe",     # KeyError: not a YAML 1.1 boolean word
    "!!timestamp x",    # AttributeError: the timestamp regexp did not match
    "!!float extrinsics",  # ValueError: could not convert string to float
    "!!python/tuple " + "[" * 600 + "]" * 600,  # RecursionError: deep=True per level
    "1:" * 50_000 + "1",  # quadratic sexagesimal int (3 s here; a minute at 900 kB)
], ids=["bad-date", "empty-int", "empty-float", "bool-word", "timestamp", "float-word",
        "deep-tuple", "sexagesimal"])
def test_yaml_values_pyyaml_cannot_convert_are_dataset_errors(seeds, value):
    path = seeds["meta_yml"]
    try:
        path.write_text(f"num_frames: {value}\n")
        with pytest.raises(DatasetError, match="meta.yml"):
            load_yaml(path, "sequence meta.yml")
    finally:
        path.write_bytes(seeds["meta_yml_bytes"])


@pytest.mark.parametrize("cut", range(1, 5))
def test_mano_pickle_truncated_inside_an_int_is_a_model_file_error(seeds, cut):
    """struct.error escaped load_mano: a cut 1-4 bytes after a BININT opcode."""
    data = seeds["mano_bytes"]
    pos = next(p for op, _, p in pickletools.genops(data) if op.name == "BININT")
    path = seeds["mano_path"]
    path.write_bytes(data[:pos + cut])
    with pytest.raises(ModelFileError, match="MANO_RIGHT.pkl"):
        load_mano(path, side="right")


@pytest.mark.parametrize("meta_value", [".inf", "-.inf", str(10**18)],
                         ids=["inf", "-inf", "10^18"])
def test_num_frames_that_is_not_a_frame_count(seeds, meta_value):
    """int(.inf) raised OverflowError out of read_sequence_meta; 10**18 frames were accepted
    (and a split index of them then built)."""
    path = seeds["meta_yml"]
    text = seeds["meta_yml_bytes"].decode()
    assert "num_frames:" in text
    try:
        lines = [f"num_frames: {meta_value}" if ln.startswith("num_frames:") else ln
                 for ln in text.splitlines()]
        path.write_text("\n".join(lines) + "\n")
        with pytest.raises(DatasetError, match="num_frames|malformed"):
            read_sequence_meta(seeds["dex"].root, seeds["subject"], seeds["sequence"])
    finally:
        path.write_bytes(seeds["meta_yml_bytes"])


def test_huge_integers_in_calibration_files_are_dataset_errors(seeds):
    """np.asarray / float of a 400-digit int raised OverflowError out of the reader."""
    big = "9" * 400
    dex = seeds["dex"]
    path = seeds["mano_yml"]
    try:
        path.write_text(f"betas: [{', '.join([big] * 10)}]\n")
        reader = DexYCBReader(DexYCBConfig(dex.root, dex.mano_root, strict=False))
        with pytest.raises(DatasetError, match="mano.yml"):
            reader.betas(seeds["calib"])
    finally:
        path.write_bytes(seeds["mano_yml_bytes"])
    serial = "836212060125"
    intr = Path(dex.root) / "calibration" / "intrinsics" / f"{serial}_640x480.yml"
    original = intr.read_bytes()
    try:
        intr.write_text(f"color: {{fx: {big}, fy: 1.0, ppx: 1.0, ppy: 1.0}}\n")
        reader = DexYCBReader(DexYCBConfig(dex.root, dex.mano_root, strict=False))
        with pytest.raises(DatasetError, match="640x480.yml"):
            reader.intrinsics(serial)
    finally:
        intr.write_bytes(original)


@pytest.mark.parametrize("key,value", [
    ("obj_scale", pickle.LONG1 + bytes([170]) + b"\xff" * 169 + b"\x7f"),
    ("verts_3d", pickle.MARK + pickle.LONG1 + bytes([170]) + b"\xff" * 169 + b"\x7f"
     + pickle.LIST),
], ids=["obj_scale", "verts_3d"])
def test_obman_numbers_too_large_for_a_float_are_dataset_errors(seeds, obman_reader, key, value):
    """float(10**400) / np.asarray([10**400]) raised OverflowError out of ObManReader.load."""
    seeds["meta_pkl"].write_bytes(hf.append_items(seeds["meta_bytes"], {key: value}))
    try:
        with pytest.raises(DatasetError, match=key):
            obman_reader.load(seeds["obman_id"], with_image=False)
    finally:
        seeds["meta_pkl"].write_bytes(seeds["meta_bytes"])
