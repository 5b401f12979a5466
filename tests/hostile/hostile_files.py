"""Hand-written hostile files (issue 12), byte for byte as an attacker would write them.

Shared by the fuzzing module's worst cases (run in a bounded subprocess) and the allocation
tests. Pickles are assembled from opcodes so that each one is exactly the attack it names
(pickle.dumps could not write most of them).
"""

from __future__ import annotations

import io
import pickle
import struct
import zipfile

import numpy as np

P = pickle
PROTO2 = P.PROTO + b"\x02"


def G(module: str, name: str) -> bytes:
    """GLOBAL module.name."""
    return P.GLOBAL + f"{module}\n{name}\n".encode()


def I(n: int) -> bytes:  # noqa: E743 - named after the opcode
    """BININT n."""
    return P.BININT + struct.pack("<i", n)


def B(data: bytes) -> bytes:
    """SHORT_BINBYTES data."""
    return P.SHORT_BINBYTES + bytes([len(data)]) + data


def U(text: str) -> bytes:
    """SHORT_BINUNICODE text."""
    data = text.encode()
    return P.SHORT_BINUNICODE + bytes([len(data)]) + data


def put(i: int) -> bytes:
    return P.LONG_BINPUT + struct.pack("<I", i)


def get(i: int) -> bytes:
    return P.LONG_BINGET + struct.pack("<I", i)


def whole(body: bytes) -> bytes:
    return PROTO2 + body + P.STOP


def tuple_tower(depth: int, base: int = 1000) -> bytes:
    """Pushes t_depth, where t_0 = None and t_{k+1} = (t_k, t_k) shares t_k through the memo:
    ~12 bytes a level, 2**depth leaves once every reference is followed (hash, str, repr)."""
    out = P.NONE
    for k in range(depth):
        out += put(base + k) + get(base + k) + P.TUPLE2
    return out


def list_tower(depth: int, base: int = 1000, leaf: bytes = P.BINFLOAT + struct.pack(">d", 0.5)
               ) -> bytes:
    """Pushes l_depth, where l_{k+1} = [l_k, l_k] (shared): np.asarray sees 2**depth floats."""
    out = leaf
    for k in range(depth):
        out += put(base + k) + P.POP + P.MARK + get(base + k) + get(base + k) + P.LIST
    return out


def dict_with(pairs: dict[str, bytes]) -> bytes:
    """Pushes a dict whose values are the given opcode snippets (keys are plain strings)."""
    out = P.EMPTY_DICT + P.MARK
    for key, value in pairs.items():
        out += U(key) + value
    return out + P.SETITEMS


def append_items(data: bytes, pairs: dict[str, bytes]) -> bytes:
    """A pickled dict with more items set before its STOP (values are opcode snippets)."""
    assert data.endswith(P.STOP)
    extra = b"".join(U(k) + v + P.SETITEM for k, v in pairs.items())
    return data[:-1] + extra + P.STOP


# ----------------------------------------------------------------------------- the attacks
def ndarray_call() -> bytes:
    """``numpy.ndarray((100000, 100000))``: 40 bytes for 75 GiB."""
    return whole(G("numpy", "ndarray") + P.MARK + I(100_000) + I(100_000) + P.TUPLE
                 + P.TUPLE1 + P.REDUCE)


def ndarray_newobj() -> bytes:
    """``ndarray.__new__(ndarray, (100000, 100000))`` through NEWOBJ."""
    return whole(G("numpy", "ndarray") + P.MARK + I(100_000) + I(100_000) + P.TUPLE
                 + P.TUPLE1 + P.NEWOBJ)


def reconstruct_huge() -> bytes:
    """``_reconstruct(ndarray, (100000, 100000), b'b')``: numpy allocates the placeholder."""
    return whole(G("numpy.core.multiarray", "_reconstruct") + G("numpy", "ndarray")
                 + P.MARK + I(100_000) + I(100_000) + P.TUPLE + B(b"b") + P.TUPLE3 + P.REDUCE)


def bytes_of_numpy_int(n: int = 1_500_000_000) -> bytes:
    """``bytes(numpy.int64(n))``: n zero bytes from a numpy integer (``isinstance(x, int)``
    is False for it)."""
    scalar = (G("numpy.core.multiarray", "scalar") + G("numpy", "dtype") + U("i8")
              + P.NEWFALSE + P.NEWTRUE + P.TUPLE3 + P.REDUCE + B(struct.pack("<q", n))
              + P.TUPLE2 + P.REDUCE)
    return whole(G("builtins", "bytes") + scalar + P.TUPLE1 + P.REDUCE)


def tower_as_dict_key(depth: int = 40) -> bytes:
    """A dict keyed by a 40-level shared tuple: hashing it takes 2**40 steps, in C."""
    return whole(P.EMPTY_DICT + tuple_tower(depth) + P.NONE + P.SETITEM)


def str_of_tower(depth: int = 40) -> bytes:
    """``str(t_40)``: a 2**40-leaf repr."""
    return whole(G("builtins", "str") + tuple_tower(depth) + P.TUPLE1 + P.REDUCE)


def frozenset_of_tower(depth: int = 40) -> bytes:
    return whole(G("builtins", "frozenset") + tuple_tower(depth) + P.TUPLE1 + P.TUPLE1
                 + P.REDUCE)


def npy_member(shape, dtype, payload: bytes) -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buf, {"descr": np.dtype(dtype).str, "fortran_order": False, "shape": shape})
    return buf.getvalue() + payload


def npz_bytes(members: dict[str, bytes]) -> bytes:
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", compression=zipfile.ZIP_DEFLATED) as z:
        for name, data in members.items():
            z.writestr(f"{name}.npy", data)
    return buf.getvalue()


def mano_npz_huge_member() -> bytes:
    """A MANO npz (right format tag) whose ``v_template`` declares (10**9, 3) float64 (24 GB)
    in a 100-byte header: ``np.load`` allocates it before reading."""
    fmt = np.array("sdfprep-mano-1")
    return npz_bytes({"format": npy_member((), fmt.dtype, fmt.tobytes()),
                      "v_template": npy_member((10**9, 3), "<f8", b"\0" * 64)})


def mano_pickle_with_huge_sparse(columns: int = 10**11) -> bytes:
    """The synthetic MANO dict with a ``J_regressor`` csr matrix of dense shape (2, 10**11):
    a valid, empty sparse matrix (a 3-entry indptr) that ``toarray()`` makes 1.6 TB."""
    import scipy.sparse as sp

    from sdfprep.synthetic.mano import make_synthetic_mano

    d = make_synthetic_mano("right")
    d["J_regressor"] = sp.csr_matrix((2, columns))
    return pickle.dumps(d, protocol=2)


def yaml_sexagesimal(parts: int = 450_000) -> str:
    """A meta.yml whose num_frames is a sexagesimal int of 450k parts (~900 kB, under the 1 MB
    bound): PyYAML converts it with 450k big-int multiplications (about a minute)."""
    return "num_frames: " + "1:" * parts + "1\n"


def yaml_alias_expansion(levels: int = 20) -> str:
    """A mano.yml whose betas expand to 3**20 floats through 60 aliases (within the old
    64-alias bound): ``np.asarray`` of it asks for 28 GB."""
    lines = ["l0: &l0 [0.5, 0.5, 0.5]"]
    for k in range(1, levels):
        lines.append(f"l{k}: &l{k} [*l{k - 1}, *l{k - 1}, *l{k - 1}]")
    lines.append(f"betas: *l{levels - 1}")
    return "\n".join(lines) + "\n"
