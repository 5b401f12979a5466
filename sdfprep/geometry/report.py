"""One mesh described: what ``sdfprep inspect-mesh`` prints (topology, twins, sign, verdict)."""

from __future__ import annotations

from .double_sided import double_sided_test
from .mesh import as_mesh_arrays, mesh_topology
from .signed import MeshSDF


def mesh_report(vertices, faces, double_sided: bool = True, name: str = "mesh",
                double_sided_result=None) -> dict:
    """A JSON-ready description of a mesh as sdfprep sees it.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
    faces : (F, 3) array_like of int
    double_sided : bool
        Also run the double-sided test (~1 s per 10k triangles).
    name : str
        For messages.
    double_sided_result : DoubleSidedResult, optional
        With ``double_sided``: the test's result for this mesh, already computed (reported
        instead of running the test again).

    Returns
    -------
    dict
        ``stored``: topology of the mesh as given (after merging bit-identical vertices);
        ``twins``: the twin sets found and what was done with them
        (:class:`~sdfprep.geometry.twins.TwinReport`); ``single_sided``: topology and signed
        volume (the vertices' unit cubed) of the mesh the sign is computed from;
        ``sign_method``; and, with ``double_sided``, the test's verdict and ratios.
    """
    v, f = as_mesh_arrays(vertices, faces, name)
    stored = mesh_topology(v, f)
    m = MeshSDF(v, f, name=name)
    t = m.topology

    def topo(x):
        return {"faces": x.n_faces, "closed": x.is_closed, "components": x.components,
                "boundary_edges": x.boundary_edges, "nonmanifold_edges": x.nonmanifold_edges,
                "misoriented_edges": x.misoriented_edges,
                "coplanar_part_faces": x.coplanar_part_faces, "volume": x.volume}

    report = {"vertices": int(len(v)), "faces": int(len(f)), "stored": topo(stored),
              "twins": m.twins.as_dict(), "single_sided": topo(t), "sign_method": m.method}
    if double_sided:
        r = (double_sided_result if double_sided_result is not None
             else double_sided_test(v, f, name=name))
        report["double_sided"] = {"rejected": r.rejected, "wrong_obs_ratio": r.wrong_obs_ratio,
                                  "bad_tri_ratio": r.bad_tri_ratio,
                                  "bad_triangles": r.bad_triangles,
                                  "observations": r.observations}
    return report
