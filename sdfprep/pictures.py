"""Pictures of a build: one sample at a glance, one mesh's defects, a build's statistics.

Every picture is a PNG drawn headless (matplotlib's Agg canvas on a bare ``Figure``: no
pyplot, no display, the process-wide backend untouched) and written atomically. matplotlib is
imported only when a picture is drawn (:func:`sdfprep._optional.require`), so ``import
sdfprep`` stays light. What each panel shows is in ``docs/pictures.md``.

* :func:`sample_card`: a kept sample from the build's output only: the embedded image with
  the projected joints and object centroid, three orthographic views of the stored points
  inside the hand (by part) and the object, SDF slices through the wrist interpolated from
  the stored points near the plane, and the sample's filter measurements;
* :func:`rejected_card`: a sample the build did not keep, from the input tree
  (:func:`reader_from_build` recreates the build's reader from ``build.json``): the image,
  the hand and object mesh vertices in three views and the manifest's reason;
* :func:`card` picks one of the two from the manifest; :func:`write_cards` draws many;
* :func:`mesh_picture`: a mesh from five views with its open and non-manifold edges, twin
  triangles and the triangles the double-sided test found bad (:func:`mesh_defects`);
* :func:`stats_picture`: a build's statistics (``sdfprep stats --plot``).

Each returns a :class:`Picture`: the file, its pixel size and, per panel, its pixel box and
how many data items were drawn in it (what the tests check).

Frames and units: the stored points and ``*_wrist`` arrays are in the wrist frame (origin at
MANO joint 0, OpenCV camera axes: x right, y down, z forward), ``*_cam`` arrays in the camera
frame; metres, drawn in millimetres. Signed distances are negative inside.
"""

from __future__ import annotations

import io
import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ._files import Target, atomic_write, plain_name
from ._optional import require
from .errors import ConfigError, DatasetError, SdfprepError
from .filters import Rejection
from .store.layout import BuildLayout
from .store.reader import ShardReader, resolve_source
from .store.records import Manifest, ScaleSummary, read_build_json
from .tolerances import WRIST_DISCREPANCY_MAX_M

log = logging.getLogger(__name__)

__all__ = ["MeshDefects", "Picture", "SliceGrid", "card", "mesh_defects", "mesh_picture",
           "project_points", "reader_from_build", "rejected_card", "sample_card",
           "stats_picture", "wrist_slice", "write_cards"]

#: Resolution of the pictures (pixels per inch of the figure sizes below).
DPI = 100
#: Coarse hand parts (``point_labels`` column 0) and the colours they are drawn in.
PART_NAMES = ("palm", "thumb", "index", "middle", "ring", "little")
PART_COLOURS = ("#7f7f7f", "#d62728", "#ff7f0e", "#2ca02c", "#1f77b4", "#9467bd")
#: Colour of the object's inside points and vertices.
OBJECT_COLOUR = "#8c564b"
#: Bones of the 21-joint hand (0 wrist, 1-4 thumb MCP..tip, 5-8 index, ..., 17-20 little).
BONES = tuple((0 if j % 4 == 1 else j - 1, j) for j in range(1, 21))
#: Three orthographic views in the wrist frame (OpenCV axes): name, horizontal axis,
#: vertical axis, depth axis and the sign that makes larger depth values farther away.
VIEWS = (("front (camera): x right, y down", 0, 1, 2, 1.0),
         ("top: x right, z away from the camera up", 0, 2, 1, -1.0),
         ("side: z right, y down", 2, 1, 0, -1.0))
AXIS_NAMES = ("x", "y", "z")
#: The SDF slices: the stored points within this half-width of the plane z = 0 (the wrist,
#: parallel to the image) are interpolated, starting at the first value and doubling until
#: :data:`SLICE_MIN_POINTS` points are in the slab or the last value is reached (metres).
SLICE_HALF_WIDTHS = (0.002, 0.004, 0.008, 0.016)
SLICE_MIN_POINTS = 1500
#: Grid of the interpolated slices (cells per side).
SLICE_GRID = 160
#: Margin around the hand and object (metres) framed by the slices.
SLICE_MARGIN = 0.015


@dataclass(frozen=True)
class Picture:
    """A PNG written by this module.

    Attributes
    ----------
    path : Path
    width, height : int
        Pixels.
    panels : dict
        Panel name -> ``(left, top, right, bottom)``: its axes' box in the PNG, pixels from
        the top-left corner.
    data : dict
        Panel name -> number of data items drawn in it (points, triangles, bars, joints,
        text lines); 0 for a panel that could only say why it is empty.
    texts : dict
        Panel name -> the text drawn in a text panel.
    """

    path: Path
    width: int
    height: int
    panels: dict
    data: dict
    texts: dict


# ---------------------------------------------------------------------------- drawing


def _figure(width_in: float, height_in: float):
    """A bare matplotlib Figure on an Agg canvas (headless; pyplot is never imported)."""
    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=(width_in, height_in), dpi=DPI, facecolor="white",
                 layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def _save(fig, path, panels: dict, data: dict, texts: dict | None = None) -> Picture:
    """Lay the figure out, write it as PNG (atomically) and measure its panels."""
    path = Path(path)
    buf = io.BytesIO()
    # one draw: the constrained layout runs inside savefig and the axes keep the positions
    # it gave them, so the boxes measured below are those of the PNG (same dpi, no cropping)
    fig.savefig(buf, format="png", dpi=DPI, facecolor="white")
    width, height = fig.canvas.get_width_height()
    boxes = {}
    for name, ax in panels.items():
        bb = ax.get_window_extent()
        boxes[name] = (int(round(bb.x0)), int(round(height - bb.y1)),
                       int(round(bb.x1)), int(round(height - bb.y0)))
    if path.is_dir():
        raise ConfigError(f"{path} is a directory: give the PNG's file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, buf.getvalue())
    except OSError as exc:
        raise SdfprepError(f"cannot write {path} ({exc})") from exc
    log.debug("wrote %s (%d x %d)", path, width, height)
    return Picture(path, int(width), int(height), boxes, {k: int(v) for k, v in data.items()},
                   dict(texts or {}))


def _empty(ax, why: str) -> int:
    """Say in an axes why it holds no data; returns 0 (its data count)."""
    ax.text(0.5, 0.5, why, ha="center", va="center", wrap=True, fontsize=9,
            transform=ax.transAxes)
    ax.set_xticks([])
    ax.set_yticks([])
    return 0


def _text_panel(ax, lines: list[str], title: str) -> int:
    ax.axis("off")
    ax.set_title(title, loc="left", fontsize=10)
    ax.text(0.0, 1.0, "\n".join(lines), ha="left", va="top", family="monospace",
            fontsize=8, transform=ax.transAxes)
    return len(lines)


def _decode_image(data: bytes):
    """(H, W, 3) uint8 of encoded image bytes, or (None, why not): decoded under
    :func:`sdfprep._images.decode_image`'s pixel bound."""
    if not data:
        return None, "no image embedded (--no-images?)"
    from ._images import decode_image

    try:
        return np.asarray(decode_image(data, "embedded image", what="image")), ""
    except DatasetError as exc:
        return None, str(exc).removeprefix("embedded image: ")


def project_points(points_cam, intrinsics) -> np.ndarray:
    """Pixel coordinates of camera-frame points.

    Parameters
    ----------
    points_cam : (N, 3) array_like of float
        Camera frame (OpenCV axes), metres.
    intrinsics : (3, 3) array_like of float
        Pixel intrinsics of the image the points are drawn on.

    Returns
    -------
    (N, 2) float64
        ``(u, v)`` pixels (u right, v down); NaN for points not in front of the camera.
    """
    p = np.asarray(points_cam, np.float64).reshape(-1, 3)
    uvw = p @ np.asarray(intrinsics, np.float64).T
    with np.errstate(divide="ignore", invalid="ignore"):
        uv = uvw[:, :2] / uvw[:, 2:3]
    uv[p[:, 2] <= 0] = np.nan
    return uv


def _image_panel(ax, image_bytes: bytes, intrinsics, joints_cam, centroid_cam) -> int:
    """The image with the projected joints (skeleton by finger) and object centroid (star).

    Returns the number of projected points inside the image."""
    img, why = _decode_image(image_bytes)
    k = np.asarray(intrinsics, np.float64)
    if img is not None:
        h, w = img.shape[:2]
        ax.imshow(img, extent=(0, w, h, 0), interpolation="nearest")
        ax.set_title("image, projected joints and object centroid", fontsize=10)
    else:  # the frame the intrinsics imply (principal point at the centre)
        w, h = max(2 * k[0, 2], 1.0), max(2 * k[1, 2], 1.0)
        ax.set_facecolor("#f0f0f0")
        ax.set_title(f"{why}:\nprojected joints and object centroid", fontsize=9)
    uv = project_points(joints_cam, k)
    c = project_points(np.asarray(centroid_cam, np.float64)[None], k)
    for a, b in BONES:
        ax.plot(uv[[a, b], 0], uv[[a, b], 1], "-", lw=1.5,
                color=PART_COLOURS[1 + (b - 1) // 4])
    colours = [PART_COLOURS[0]] + [PART_COLOURS[1 + (j - 1) // 4] for j in range(1, 21)]
    ax.scatter(uv[:, 0], uv[:, 1], s=14, c=colours, edgecolors="white", linewidths=0.5,
               zorder=3)
    ax.scatter(c[:, 0], c[:, 1], s=160, marker="*", c=OBJECT_COLOUR, edgecolors="white",
               linewidths=0.8, zorder=4)
    ax.set_xlim(0, w)
    ax.set_ylim(h, 0)
    ax.set_aspect("equal")
    allp = np.vstack([uv, c])
    inside = (allp[:, 0] >= 0) & (allp[:, 0] <= w) & (allp[:, 1] >= 0) & (allp[:, 1] <= h)
    return int(inside.sum())


def _rgba(colours) -> np.ndarray:
    """(N, 4) float RGBA of matplotlib colour names."""
    from matplotlib.colors import to_rgba_array

    return to_rgba_array(list(colours))


def _view_panels(axes, positions, colours, what: str) -> list[int]:
    """Scatter ``positions`` (N, 3) metres, wrist frame, in the three :data:`VIEWS`, farthest
    first (so nearer points cover farther ones), ``colours`` (N, 4) RGBA. Returns the points
    drawn per view."""
    counts = []
    p = np.asarray(positions, np.float64).reshape(-1, 3) * 1e3
    colours = np.asarray(colours, np.float64).reshape(-1, 4)
    for ax, (title, hx, vy, depth, sign) in zip(axes, VIEWS, strict=True):
        if not len(p):
            counts.append(_empty(ax, f"no {what}"))
            continue
        order = np.argsort(-sign * p[:, depth], kind="stable")
        size = 1.5 if len(p) > 5000 else 5.0  # a few mesh vertices must stay visible
        ax.scatter(p[order, hx], p[order, vy], s=size, c=colours[order], linewidths=0,
                   rasterized=True)
        ax.set_aspect("equal", adjustable="datalim")
        if vy == 1:
            ax.invert_yaxis()  # y points down (OpenCV)
        ax.set_xlabel(f"{AXIS_NAMES[hx]} (mm)", fontsize=8)
        ax.set_ylabel(f"{AXIS_NAMES[vy]} (mm)", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.set_title(title, fontsize=9)
        counts.append(len(p))
    return counts


# ---------------------------------------------------------------------------- a kept sample


@dataclass(frozen=True)
class _Stored:
    """What a build stores about one kept sample (read through :mod:`sdfprep.store`)."""

    sample_id: str
    dataset: str
    split: str
    fields: dict        # samples/<name> -> this sample's value
    points: np.ndarray  # (N, 5) float32: x, y, z (wrist frame), sdf_hand, sdf_obj, metres
    labels: np.ndarray  # (N, 3) uint8: coarse part, fine part, noise level
    image: bytes
    meta_json: dict
    entry: dict         # the manifest's columns for this sample
    config: dict        # the build configuration (manifest)
    scale: ScaleSummary | None
    shard_file: str
    row: int


def _manifest_entry(m: Manifest, sample_id: str) -> dict:
    ids = m.samples["id"]
    try:
        i = ids.index(sample_id)
    except ValueError:
        raise DatasetError(f"sample {sample_id!r} is not in this build (its manifest lists "
                           f"{len(ids)} samples, e.g. {', '.join(ids[:3])})") from None
    return {name: col[i] for name, col in m.samples.items()}


def _load_stored(build_dir, sample_id: str) -> _Stored:
    out = Path(build_dir)
    m = Manifest.load(out)
    entry = _manifest_entry(m, sample_id)
    if entry["status"] != "kept":
        raise DatasetError(f"{out}: sample {sample_id} was not kept ({entry['status']}: "
                           f"{entry['reason']}); its card is drawn from the inputs "
                           "(rejected_card)")
    index = resolve_source(out)
    pos = index.sample_id.index(sample_id)
    k, row = int(index.shard[pos]), int(index.row[pos])
    layout = BuildLayout(out)
    scale = ScaleSummary.load(layout.scale_factors) if layout.scale_factors.exists() else None
    reader = ShardReader(index.shard_paths)
    try:
        meta = reader.meta(k)
        reader.check_row(k, row)
        fields = {name: meta[name][row] for name in meta
                  if name not in ("block_rows", "images_offsets", "meta_json_offsets",
                                  "attrs")}
        points, labels, _ = reader.sample_blocks(k, row, labels=True)
        image = reader.payload(k, "images", row)
        meta_json = reader.meta_json(k, row)
    finally:
        reader.close()
    return _Stored(sample_id, m.dataset, m.split, fields, points, labels, image, meta_json,
                   entry, m.config, scale, index.shard_paths[k], row)


def _text(value) -> str:
    return value.decode() if isinstance(value, bytes) else str(value)


def _mm(x) -> str:
    return f"{float(x) * 1e3:.2f} mm"


def _filter_lines(s: _Stored) -> list[str]:
    """The build's filters, each with what this sample measured against it."""
    c, f = s.config, s.fields
    lines = []
    if s.dataset == "dexycb":
        lines.append(f"  {Rejection.SIDE.label}: {_text(f['hand_side'])} hand")
        lines.append(f"  {Rejection.INVALID_FRAME.label}: passed the reader's prefilter")
    limit = WRIST_DISCREPANCY_MAX_M.get(s.dataset)
    wd = float(f["wrist_discrepancy"])
    if c.get("check_plausibility", True) and limit is not None:
        lines.append(f"  {Rejection.IMPLAUSIBLE_HAND.label}: wrist {_mm(wd)} from the MANO "
                     f"wrist (<= {_mm(limit)})")
    else:
        lines.append(f"  {Rejection.IMPLAUSIBLE_HAND.label}: not checked (wrist {_mm(wd)})")
    contact = np.asarray(f["contact"], np.float64)
    threshold, rule = c.get("contact_threshold"), c.get("contact_rule", "vertex")
    if threshold is not None:
        d = contact[1] if rule == "vertex" else contact[0]
        lines.append(f"  {Rejection.NO_CONTACT.label}: {rule} distance {_mm(d)} "
                     f"(<= {_mm(threshold)})")
    else:
        lines.append(f"  {Rejection.NO_CONTACT.label}: not a filter of this build")
    ds = c.get("double_sided") or {}
    for name, key in (("object", Rejection.DOUBLE_SIDED_OBJECT),
                      ("hand", Rejection.DOUBLE_SIDED_HAND)):
        wrong, bad, tested = (float(x) for x in f[f"double_sided_{name}"])
        verdict = (f"wrong observations {wrong:.4f} (<= {ds.get('max_wrong_obs_ratio', '?')}),"
                   f" bad triangles {bad:.4f} (<= {ds.get('max_bad_tri_ratio', '?')})"
                   if tested else "passed by proof (closed, outward)")
        applied = "" if c.get("reject_double_sided", True) else " [not rejecting]"
        lines.append(f"  {key.label}: {verdict}{applied}")
    inside = np.asarray(f["inside_fraction"], np.float64)
    floor = float(c.get("min_inside_fraction", 0.0))
    for key, frac in ((Rejection.NO_INTERIOR_OBJECT, inside[1]),
                      (Rejection.NO_INTERIOR_HAND, inside[0])):
        lines.append(f"  {key.label}: {100 * frac:.1f} % of its near-surface points inside "
                     f"(>= {100 * floor:.1f} %)")
    if s.entry.get("flag"):
        lines.append(f"  FLAGGED (kept from the id list): {s.entry['flag'][:70]}")
    return lines


def _sample_lines(s: _Stored) -> list[str]:
    f = s.fields
    contact = np.asarray(f["contact"], np.float64)
    tw = [int(x) for x in f["twins_object"]]
    dso, dsh = (np.asarray(f[n], np.float64) for n in ("double_sided_object",
                                                       "double_sided_hand"))
    centre = np.asarray(f["norm_centre"], np.float64) * 1e3
    r_in = float(f["inside_radius"])
    sf = s.scale.scale_factor if s.scale is not None else None
    sign = [_text(x) for x in f["sign_method"]]
    lines = [
        f"{s.dataset} {s.split}, sample {s.sample_id}: kept, {Path(s.shard_file).name} row "
        f"{s.row}",
        f"object {_text(f['object_model_id'])}, hand {_text(f['hand_side'])}, image "
        f"{_text(f['image_path'])}",
        "filters passed:", *_filter_lines(s),
        f"sign methods: hand {sign[0]}, object {sign[1]} "
        f"({int(f['exact_winding_points'])} points needed exact winding numbers)",
        f"contact: mesh-mesh {_mm(contact[0])}, vertex-vertex {_mm(contact[1])}, "
        f"intersecting {'yes' if contact[2] else 'no'}",
        f"  penetration: hand in object {_mm(contact[3])}, object in hand {_mm(contact[4])}",
        f"double-sided ratios (wrong obs / bad tri): object {dso[0]:.4f} / {dso[1]:.4f}"
        f"{'' if dso[2] else ' (not tested)'}, hand {dsh[0]:.4f} / {dsh[1]:.4f}"
        f"{'' if dsh[2] else ' (by proof)'}",
        f"twin faces (object): {tw[0]} sets, {tw[1]} two-sided, {tw[2]} turned outwards, "
        f"{tw[3]} dropped, {tw[4]} seen from both sides",
        f"normalisation (wrist frame): centre ({centre[0]:.1f}, {centre[1]:.1f}, "
        f"{centre[2]:.1f}) mm, radius {_mm(f['norm_radius'])}; x_norm = (x - c) / r",
        f"inside radius {_mm(r_in)} -> 1/r {1.0 / r_in:.4f}; mesh radius "
        f"{_mm(f['mesh_radius'])}" if r_in > 0 else "inside radius 0",
        "build scale factor " + (f"{sf:.4f} (1 / {_mm(1.0 / sf)}, over {s.scale.samples} "
                                 "kept samples)" if sf else "n/a (scale_factors.json)"),
        f"MANO fit residual {_mm(f['mano_fit_error'])}; object scale "
        f"{float(f['object_scale']):.4f}; seed {int(f['seed'])}; built in "
        f"{float(f['seconds']):.2f} s",
    ]
    return lines


@dataclass(frozen=True)
class SliceGrid:
    """A signed-distance slice interpolated from stored points (see :func:`wrist_slice`).

    Attributes
    ----------
    x, y : (G,) float64
        Grid coordinates, metres, wrist frame (x right, y down).
    values : (G, G) float64
        ``values[i, j]`` at ``(x[j], y[i])``, metres; NaN outside the convex hull of the
        points used.
    points : (n, 2) float64
        The stored points used, projected onto the plane (x, y), metres.
    half_width : float
        The slab: points with ``|z| < half_width`` (metres) were used.
    """

    x: np.ndarray
    y: np.ndarray
    values: np.ndarray
    points: np.ndarray
    half_width: float


def _slice_extent(points: np.ndarray) -> tuple[float, float, float, float]:
    """x/y range framing every stored point inside the hand or the object, plus a margin."""
    inside = (points[:, 3] < 0) | (points[:, 4] < 0)
    p = points[inside] if inside.any() else points
    lo, hi = p[:, :2].min(axis=0) - SLICE_MARGIN, p[:, :2].max(axis=0) + SLICE_MARGIN
    return float(lo[0]), float(hi[0]), float(lo[1]), float(hi[1])


def wrist_slice(points, column: int, *, extent=None, grid: int = SLICE_GRID,
                half_widths=SLICE_HALF_WIDTHS, min_points: int = SLICE_MIN_POINTS) -> SliceGrid:
    """The SDF on the plane z = 0 through the wrist, from the stored points near it.

    A build stores scattered points, not a grid: the slice interpolates linearly, on the
    Delaunay triangulation of their (x, y) (``matplotlib.tri``), the SDF of the stored points
    whose ``|z|`` is below a half-width: the smallest of ``half_widths`` holding
    ``min_points`` points, else the largest. Within the slab the points' z is ignored: a
    value is off by at most the half-width times the SDF's slope (<= 1).

    Parameters
    ----------
    points : (N, 5) array_like of float
        x, y, z (wrist frame), sdf_hand, sdf_obj; metres.
    column : {3, 4}
        Which signed distance: 3 hand, 4 object.
    extent : (xmin, xmax, ymin, ymax), optional
        Metres; default: around every inside point, plus :data:`SLICE_MARGIN`.
    grid : int
        Cells per side.
    half_widths : sequence of float
        Slab half-widths to try (metres), increasing.
    min_points : int

    Returns
    -------
    SliceGrid

    Raises
    ------
    DatasetError
        Fewer than 3 distinct stored points in the widest slab, or all on a line (nothing
        to interpolate).
    """
    require("matplotlib")
    import matplotlib.tri as mtri

    p = np.asarray(points, np.float64)
    if column not in (3, 4):
        raise ConfigError(f"slice column must be 3 (sdf_hand) or 4 (sdf_obj), got {column}")
    for w in half_widths:
        slab = p[np.abs(p[:, 2]) < w]
        if len(slab) >= min_points:
            break
    # one value per (x, y): a triangulation refuses repeated positions
    _, first = np.unique(slab[:, :2], axis=0, return_index=True)
    slab = slab[np.sort(first)]
    if len(slab) < 3:
        raise DatasetError(f"only {len(slab)} stored points lie within {w * 1e3:g} mm of the "
                           "wrist plane: no slice can be interpolated")
    x0, x1, y0, y1 = extent if extent is not None else _slice_extent(p)
    gx, gy = np.linspace(x0, x1, grid), np.linspace(y0, y1, grid)
    xx, yy = np.meshgrid(gx, gy)
    try:
        tri = mtri.Triangulation(slab[:, 0], slab[:, 1])
        values = mtri.LinearTriInterpolator(tri, slab[:, column])(xx, yy)
    except (RuntimeError, ValueError) as exc:  # all slab points on a line
        raise DatasetError(f"the stored points near the wrist plane are degenerate ({exc})"
                           ) from exc
    return SliceGrid(gx, gy, np.ma.filled(values.astype(np.float64), np.nan), slab[:, :2],
                     float(w))


def _slice_panel(fig, ax, sl: SliceGrid, name: str) -> int:
    """Draw one slice (diverging colours centred on 0, zero contour in black, mm)."""
    from matplotlib.colors import TwoSlopeNorm

    v = sl.values * 1e3
    finite = v[np.isfinite(v)]
    if not len(finite):
        return _empty(ax, f"{name}: the slab's points do not cover the framed region")
    # separate scales inside (down to the deepest value) and outside (to the 98th
    # percentile), so that the thin inside, a few mm deep, is as visible as the outside
    norm = TwoSlopeNorm(0.0, vmin=min(float(finite.min()), -0.5),
                        vmax=max(float(np.percentile(finite, 98)), 0.5))
    ext = (sl.x[0] * 1e3, sl.x[-1] * 1e3, sl.y[-1] * 1e3, sl.y[0] * 1e3)
    im = ax.imshow(np.ma.masked_invalid(v), extent=ext, origin="upper", cmap="RdBu_r",
                   norm=norm, interpolation="nearest", aspect="equal")
    ax.set_ylim(ext[2], ext[3])  # y down
    if finite.min() < 0 < finite.max():
        ax.contour(sl.x * 1e3, sl.y * 1e3, np.ma.masked_invalid(v), levels=[0.0],
                   colors="k", linewidths=1.2)
    cb = fig.colorbar(im, ax=ax, shrink=0.8)
    cb.set_label(f"{name} (mm), negative inside", fontsize=8)
    cb.ax.tick_params(labelsize=7)
    ax.set_title(f"{name} on z = 0 (wrist plane): linear interpolation (Delaunay) of\n"
                 f"the {len(sl.points)} stored points with |z| < {sl.half_width * 1e3:g} mm; "
                 "black: zero level", fontsize=8)
    ax.set_xlabel("x (mm)", fontsize=8)
    ax.set_ylabel("y (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    return int(np.isfinite(v).sum())


def sample_card(build_dir, sample_id: str, path) -> Picture:
    """Draw one kept sample of a build from what the build stores (no input needed).

    Panels (``docs/pictures.md``): ``image`` (the embedded image, joints and object centroid
    projected with the stored intrinsics), ``front`` / ``top`` / ``side`` (the stored points
    inside the hand, coloured by coarse part, and inside the object, wrist frame),
    ``slice_hand`` / ``slice_object`` (:func:`wrist_slice`), ``slab`` (the points the slices
    interpolate) and ``text`` (filters passed, sign methods, contact, double-sided ratios,
    twin faces, normalisation, the build's scale factor).

    Parameters
    ----------
    build_dir : path
        A build output directory.
    sample_id : str
        A kept sample of it.
    path : path
        The PNG written (its folder is created).

    Returns
    -------
    Picture

    Raises
    ------
    DatasetError
        Not a build, an unknown or not kept sample, unreadable shards.
    MissingDependencyError
        matplotlib is not installed.
    """
    s = _load_stored(build_dir, str(sample_id))
    fig = _figure(16, 15)
    gs = fig.add_gridspec(3, 3)
    ax = {"image": fig.add_subplot(gs[0, 0]), "text": fig.add_subplot(gs[0, 1:]),
          "front": fig.add_subplot(gs[1, 0]), "top": fig.add_subplot(gs[1, 1]),
          "side": fig.add_subplot(gs[1, 2]), "slice_hand": fig.add_subplot(gs[2, 0]),
          "slice_object": fig.add_subplot(gs[2, 1]), "slab": fig.add_subplot(gs[2, 2])}
    data = {}
    f = s.fields
    data["image"] = _image_panel(ax["image"], s.image, f["camera_intrinsics"],
                                 f["joints_cam"], f["object_centroid_cam"])
    pts = s.points.astype(np.float64)
    in_hand, in_obj = pts[:, 3] < 0, pts[:, 4] < 0
    part = np.clip(s.labels[:, 0].astype(int), 0, len(PART_COLOURS) - 1)
    colours = np.where(in_hand[:, None], _rgba(PART_COLOURS)[part], _rgba([OBJECT_COLOUR]))
    show = in_hand | in_obj
    for name, n in zip(("front", "top", "side"),
                       _view_panels([ax["front"], ax["top"], ax["side"]], pts[show, :3],
                                    colours[show], "stored point inside hand or object"),
                       strict=True):
        data[name] = n
    extent = _slice_extent(pts)
    for name, column, label in (("slice_hand", 3, "sdf_hand"), ("slice_object", 4, "sdf_obj")):
        try:
            data[name] = _slice_panel(fig, ax[name], wrist_slice(pts, column, extent=extent),
                                      label)
        except DatasetError as exc:
            data[name] = _empty(ax[name], str(exc))
    data["slab"] = _slab_panel(ax["slab"], pts, extent)
    lines = _sample_lines(s)
    data["text"] = _text_panel(ax["text"], lines, f"sample {s.sample_id}")
    _part_legend(ax["text"])
    fig.suptitle(f"{s.dataset} {s.split} sample {s.sample_id} ({Path(build_dir).name})",
                 fontsize=12)
    return _save(fig, path, ax, data, {"text": "\n".join(lines)})


def _part_legend(ax) -> None:
    """The colours of the views (parts, object), in the lower right of the text panel."""
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], ls="", marker="o", color=c, label=f"inside hand: {n}")
               for n, c in zip(PART_NAMES, PART_COLOURS, strict=True)]
    handles.append(Line2D([], [], ls="", marker="o", color=OBJECT_COLOUR,
                          label="inside object"))
    ax.legend(handles=handles, loc="lower right", fontsize=8, title="views", ncol=2,
              title_fontsize=8, frameon=False)


def _slab_panel(ax, pts: np.ndarray, extent) -> int:
    """The stored points the slices use (the widest slab the slices reached)."""
    w = SLICE_HALF_WIDTHS[-1]
    for w in SLICE_HALF_WIDTHS:
        if (np.abs(pts[:, 2]) < w).sum() >= SLICE_MIN_POINTS:
            break
    slab = pts[np.abs(pts[:, 2]) < w]
    if not len(slab):
        return _empty(ax, "no stored point near the wrist plane")
    kind = np.where(slab[:, 3] < 0, 0, np.where(slab[:, 4] < 0, 1, 2))
    ax.scatter(slab[:, 0] * 1e3, slab[:, 1] * 1e3, s=3,
               c=_rgba([PART_COLOURS[1], OBJECT_COLOUR, "#9ecae1"])[kind], linewidths=0,
               rasterized=True)
    ax.set_xlim(extent[0] * 1e3, extent[1] * 1e3)
    ax.set_ylim(extent[3] * 1e3, extent[2] * 1e3)
    ax.set_aspect("equal")
    ax.set_title(f"the {len(slab)} stored points with |z| < {w * 1e3:g} mm\n(red: inside the "
                 "hand, brown: inside the object, blue: outside)", fontsize=8)
    ax.set_xlabel("x (mm)", fontsize=8)
    ax.set_ylabel("y (mm)", fontsize=8)
    ax.tick_params(labelsize=7)
    inside = ((slab[:, 0] >= extent[0]) & (slab[:, 0] <= extent[1])
              & (slab[:, 1] >= extent[2]) & (slab[:, 1] <= extent[3]))
    return int(inside.sum())


# ---------------------------------------------------------------------------- not kept


def reader_from_build(build_dir):
    """Recreate the dataset reader a build was made with, from its ``build.json``.

    ``build.json`` records the dataset, the split, the reader's ``describe()`` (its input
    paths and options) and the options that change the output. A DexYCB build records no
    ``--hand-labels`` path; the recreated reader uses the default labels (the vertices and
    images it loads do not depend on them).

    Returns
    -------
    ObManReader or DexYCBReader

    Raises
    ------
    DatasetError
        No readable ``build.json``, a dataset without a reader, input paths not recorded
        (a build made before they were: rerun the build command, its finished shards are
        reused and ``build.json`` is rewritten with them), or a recorded path that does not
        exist here (named).
    """
    path = BuildLayout(build_dir).build_json
    d = read_build_json(path)  # typed: paths are strings, options of their kinds
    dataset, split = d["dataset"], d["split"]
    desc = d.get("reader") or {}
    # names the reader joins into its input paths (the ObMan split folder, DexYCB's setup)
    plain_name(split, f"{path}: field 'split'")
    for key in ("split", "setup", "subset"):
        if key in desc:
            plain_name(desc[key], f"{path}: field 'reader.{key}'")
    options = d.get("reader_options") or {}
    needed = {"obman": ("obman_root", "shapenet_root", "mano_root"),
              "dexycb": ("dexycb_root", "mano_root")}.get(dataset)
    if needed is None:
        raise DatasetError(f"{path}: no dataset reader for dataset {dataset!r} (obman and "
                           "dexycb builds can be drawn from their inputs)")
    absent = [k for k in needed if not desc.get(k)]
    if absent:
        raise DatasetError(f"{path}: does not record the input paths of the {dataset} reader "
                           f"({', '.join(absent)}; written by an sdfprep that did not record "
                           "them): rerun the same build command (finished shards are reused) "
                           "to record them")
    for key in (*needed, "hand_labels"):
        value = desc.get(key)
        if value and not Path(value).exists():
            raise DatasetError(f"the build's input {key} {value} (recorded in {path}) does not "
                               "exist on this machine; rejected samples are drawn from the "
                               "inputs")
    if dataset == "obman":
        from .datasets.obman import ObManConfig, ObManReader

        return ObManReader(ObManConfig(
            obman_root=desc["obman_root"], shapenet_root=desc["shapenet_root"],
            mano_root=desc["mano_root"], split=desc.get("split", split),
            wrist_cap=desc.get("wrist_cap", options.get("wrist_cap", "reference")),
            hand_labels=desc.get("hand_labels")))
    from .datasets.dexycb import DexYCBConfig, DexYCBReader

    setup, _, subset = split.partition("_")
    sides = desc.get("sides", options.get("sides", ["right"]))
    return DexYCBReader(DexYCBConfig(
        dexycb_root=desc["dexycb_root"], mano_root=desc["mano_root"],
        setup=desc.get("setup", setup), subset=desc.get("subset", subset),
        sides=tuple(sides), strict=bool(desc.get("strict", options.get("strict", True))),
        frame_step=int(desc.get("frame_step", options.get("frame_step", 1))),
        wrist_cap=desc.get("wrist_cap", options.get("wrist_cap", "reference"))))


def rejected_card(build_dir, sample_id: str, path, reader=None) -> Picture:
    """Draw a sample the build did not keep, from its inputs.

    A build stores nothing of a rejected sample but its manifest entry (reason and the
    measurements it got to); the card adds what the dataset reader loads: panels ``image``
    (the dataset image with the projected joints and object centroid), ``front`` / ``top`` /
    ``side`` (the hand and object mesh vertices, wrist frame) and ``text`` (the manifest's
    status, reason and measurements). A sample the reader cannot load gets the load error
    in ``text`` and says so in the other panels.

    Parameters
    ----------
    build_dir : path
    sample_id : str
        A rejected (or failed) sample of the build.
    path : path
        The PNG written.
    reader : SampleReader, optional
        Default: :func:`reader_from_build` (DatasetError naming a missing input path).

    Returns
    -------
    Picture
    """
    out = Path(build_dir)
    m = Manifest.load(out)
    sample_id = str(sample_id)
    entry = _manifest_entry(m, sample_id)
    if entry["status"] == "kept":
        raise DatasetError(f"{out}: sample {sample_id} was kept; draw it with sample_card")
    reader = reader if reader is not None else reader_from_build(out)
    sample, error = None, ""
    try:
        sample = reader.load(sample_id, with_image=True)
    except SdfprepError as exc:
        error = str(exc)
        log.warning("sample %s cannot be loaded for its card: %s", sample_id, exc)
    fig = _figure(16, 10.5)
    gs = fig.add_gridspec(2, 3)
    ax = {"image": fig.add_subplot(gs[0, 0]), "text": fig.add_subplot(gs[0, 1:]),
          "front": fig.add_subplot(gs[1, 0]), "top": fig.add_subplot(gs[1, 1]),
          "side": fig.add_subplot(gs[1, 2])}
    data = {}
    if sample is None:
        for name in ("image", "front", "top", "side"):
            data[name] = _empty(ax[name], "the sample cannot be loaded (see the text)")
    else:
        centroid = np.asarray(sample.object_vertices, np.float64).mean(axis=0)
        data["image"] = _image_panel(ax["image"], sample.image or b"",
                                     sample.camera_intrinsics, sample.hand_joints, centroid)
        wrist = np.asarray(sample.hand_joints[0], np.float64)
        hv = np.asarray(sample.hand_vertices, np.float64) - wrist
        ov = np.asarray(sample.object_vertices, np.float64) - wrist
        colours = np.repeat(_rgba([PART_COLOURS[1], OBJECT_COLOUR]), [len(hv), len(ov)],
                            axis=0)
        for name, n in zip(("front", "top", "side"),
                           _view_panels([ax["front"], ax["top"], ax["side"]],
                                        np.vstack([hv, ov]), colours, "mesh vertex"),
                           strict=True):
            data[name] = n
    lines = [f"{m.dataset} {m.split}, sample {sample_id}: {entry['status']}",
             *_wrap(f"reason: {entry['reason']}"),
             *_measured_lines(entry)]
    if sample is not None:
        lines.insert(1, f"object {sample.object_model_id}, hand {sample.hand_side}, image "
                        f"{sample.image_path or 'none'}")
        lines.append(f"drawn from the inputs: {len(sample.hand_vertices)} hand and "
                     f"{len(sample.object_vertices)} object vertices (red: hand, brown: "
                     "object), wrist frame")
    else:
        lines += ["the reader cannot load it:", *_wrap(error)]
    data["text"] = _text_panel(ax["text"], lines, f"sample {sample_id} (not kept)")
    fig.suptitle(f"{m.dataset} {m.split} sample {sample_id}: {entry['status']} "
                 f"({out.name})", fontsize=12)
    return _save(fig, path, ax, data, {"text": "\n".join(lines)})


def _wrap(text: str, width: int = 100) -> list[str]:
    import textwrap

    return textwrap.wrap(text, width, subsequent_indent="  ") or [""]


def _measured_lines(entry: dict) -> list[str]:
    """The manifest's measurements of a sample that was not kept (those it got to)."""
    lines = []
    if entry.get("wrist_discrepancy") is not None:
        lines.append(f"wrist discrepancy {_mm(entry['wrist_discrepancy'])}")
    ds = entry.get("double_sided_object")
    if ds:
        lines.append(f"object double-sided test: wrong observations {ds[0]:.4f}, bad "
                     f"triangles {ds[1]:.4f}")
    contact = entry.get("contact")
    if contact:
        lines.append(f"contact: mesh-mesh {_mm(contact[0])}, vertex-vertex {_mm(contact[1])}")
    tw = entry.get("twins_object")
    if tw:
        lines.append(f"twin faces (object): {tw[0]} sets, {tw[1]} two-sided, {tw[2]} turned "
                     f"outwards, {tw[3]} dropped")
    inside = entry.get("inside_fraction")
    if inside:
        lines.append(f"inside fractions: hand {100 * inside[0]:.2f} %, object "
                     f"{100 * inside[1]:.2f} %")
    if entry.get("seconds") is not None:
        lines.append(f"time spent {entry['seconds']:.2f} s")
    return lines


def card(build_dir, sample_id: str, path, reader=None) -> Picture:
    """:func:`sample_card` for a kept sample, :func:`rejected_card` otherwise."""
    entry = _manifest_entry(Manifest.load(build_dir), str(sample_id))
    if entry["status"] == "kept":
        return sample_card(build_dir, sample_id, path)
    return rejected_card(build_dir, sample_id, path, reader=reader)


def write_cards(build_dir, out_dir, *, limit: int | None = None,
                rejected: bool = False) -> list[Picture]:
    """Cards of the first ``limit`` kept samples (``rejected``: rejected samples) in
    manifest order, as ``out_dir/<id>.png`` (``<id>_rejected.png``).

    Raises
    ------
    DatasetError
        As :func:`sample_card` / :func:`reader_from_build` (checked before any card).
    ConfigError
        A negative ``limit``.
    """
    if limit is not None and limit < 0:
        raise ConfigError(f"--limit must be >= 0, got {limit}")
    m = Manifest.load(build_dir)
    want = "rejected" if rejected else "kept"
    ids = [sid for sid, st in zip(m.samples["id"], m.samples["status"], strict=True)
           if st == want][:limit]
    where = BuildLayout(build_dir).manifest
    for sid in ids:  # ids name the cards: every one checked before anything is drawn
        plain_name(sid, f"{where}: field 'id'")
    out = Target(out_dir)
    if not rejected:
        return [sample_card(build_dir, sid, out.path(f"{sid}.png")) for sid in ids]
    reader = reader_from_build(build_dir) if ids else None
    return [rejected_card(build_dir, sid, out.path(f"{sid}_rejected.png"), reader=reader)
            for sid in ids]


# ---------------------------------------------------------------------------- a mesh


@dataclass(frozen=True)
class MeshDefects:
    """What :func:`mesh_picture` highlights on a mesh.

    Attributes
    ----------
    vertices : (V, 3) float64
        As given (any frame and unit).
    faces : (F, 3) int64
    twin_faces : (F,) bool
        Triangles with the same three (bit-identical) positions as another triangle, in any
        order and winding: ShapeNet's two-sided copies (:mod:`sdfprep.geometry.twins`).
    open_edges, nonmanifold_edges : (E, 2, 3) float64
        End points of the edges of the single-sided mesh (twins reduced, what signs are
        computed from) used by exactly one triangle / by three or more.
    bad_faces : (F,) bool or None
        Triangles the double-sided test saw from both sides; None when it was not run.
    double_sided : DoubleSidedResult or None
    twins : TwinReport
    """

    vertices: np.ndarray
    faces: np.ndarray
    twin_faces: np.ndarray
    open_edges: np.ndarray
    nonmanifold_edges: np.ndarray
    bad_faces: np.ndarray | None
    double_sided: object
    twins: object


def mesh_defects(vertices, faces, *, double_sided: bool = True, config=None,
                 name: str = "mesh") -> MeshDefects:
    """Find the defects :func:`mesh_picture` draws (see :class:`MeshDefects`).

    The open and non-manifold edges are those of the single-sided mesh: the stored ShapeNet
    soup has every edge four times (each triangle twice), which would mark all of it
    non-manifold. Their counts equal ``mesh_report``'s ``single_sided`` boundary and
    non-manifold edges.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
    faces : (F, 3) array_like of int
    double_sided : bool
        Run the double-sided test (:func:`~sdfprep.geometry.double_sided.double_sided_triangles`).
    config : DoubleSidedConfig, optional
    name : str
        For error messages.
    """
    from .geometry.double_sided import double_sided_triangles
    from .geometry.mesh import as_mesh_arrays
    from .geometry.twins import single_sided, weld_positions

    v, f = as_mesh_arrays(vertices, faces, name)
    _, inverse = weld_positions(v)
    fw = inverse[f]
    good = (fw[:, 0] != fw[:, 1]) & (fw[:, 1] != fw[:, 2]) & (fw[:, 0] != fw[:, 2])
    twin = np.zeros(len(f), bool)
    if good.any():
        _, group, counts = np.unique(np.sort(fw[good], axis=1), axis=0, return_inverse=True,
                                     return_counts=True)
        twin[good] = counts[group.reshape(-1)] > 1
    single = single_sided(v, f)
    sv, sf = single.vertices, single.sign_faces
    open_e = nonmanifold = np.zeros((0, 2, 3))
    if len(sf):
        edges = np.sort(np.concatenate([sf[:, [0, 1]], sf[:, [1, 2]], sf[:, [2, 0]]]), axis=1)
        uniq, counts = np.unique(edges, axis=0, return_counts=True)
        open_e = sv[uniq[counts == 1]]
        nonmanifold = sv[uniq[counts > 2]]
    result = bad = None
    if double_sided:
        result, bad = double_sided_triangles(v, f, config, name=name)
    return MeshDefects(v, f, twin, open_e, nonmanifold, bad, result, single.report)


#: Colours of :func:`mesh_picture`: the factor twin triangles' grey is multiplied by, bad
#: triangles, open edges, non-manifold edges.
TWIN_TINT = np.array([0.45, 0.65, 1.0])
BAD_COLOUR = "#ff7f0e"
OPEN_COLOUR = "#d62728"
NONMANIFOLD_COLOUR = "#e377c2"
#: The five views of :func:`mesh_picture`: title and the direction the viewer looks along.
MESH_VIEWS = (("looking along -z", (0.0, 0.0, -1.0)), ("looking along +z", (0.0, 0.0, 1.0)),
              ("looking along -y", (0.0, -1.0, 0.0)), ("looking along -x", (-1.0, 0.0, 0.0)),
              ("oblique", (-1.0, -0.8, -0.6)))


def _view_basis(direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    up = np.array([0.0, 1.0, 0.0]) if abs(d[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    right = np.cross(d, up)
    right /= np.linalg.norm(right)
    return right, np.cross(right, d), d


def _mesh_view(ax, m: MeshDefects, title: str, direction) -> int:
    """One orthographic view: the surface shaded and drawn back to front (twins tinted),
    then bad triangles and defective edges on top, facing the viewer or not (x-ray).
    Returns the triangles and edges drawn."""
    from matplotlib.collections import LineCollection, PolyCollection

    right, up, d = _view_basis(direction)
    tri = m.vertices[m.faces]                              # (F, 3, 3)
    xy = np.stack([tri @ right, tri @ up], axis=-1)        # (F, 3, 2)
    depth = (tri @ d).mean(axis=1)                          # larger = farther
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    length = np.linalg.norm(normal, axis=1)
    cos = np.abs(normal @ d) / np.where(length > 0, length, 1.0)
    order = np.argsort(-depth, kind="stable")
    # the surface, back to front: grey, twin triangles tinted blue (as seen: most of a
    # ShapeNet model is twinned, and an x-ray of both copies would hide everything else)
    shade = (0.55 + 0.4 * cos)[:, None]
    colour = np.where(m.twin_faces[:, None], shade * TWIN_TINT, np.repeat(shade, 3, axis=1))
    ax.add_collection(PolyCollection(xy[order], facecolors=colour[order], edgecolors="none",
                                     rasterized=True))
    drawn = len(order)
    if m.bad_faces is not None and m.bad_faces.any():  # x-ray: seen or hidden
        ax.add_collection(PolyCollection(xy[m.bad_faces], facecolors=BAD_COLOUR, alpha=0.8,
                                         edgecolors="none", rasterized=True))
        drawn += int(m.bad_faces.sum())
    for seg, colour in ((m.open_edges, OPEN_COLOUR), (m.nonmanifold_edges, NONMANIFOLD_COLOUR)):
        if len(seg):
            ax.add_collection(LineCollection(np.stack([seg @ right, seg @ up], axis=-1),
                                             colors=colour, linewidths=1.8))
            drawn += len(seg)
    # the same square window in every view: the mesh's bounding sphere (about the centre
    # of its bounding box), seen from this side
    mid = 0.5 * (m.vertices.min(axis=0) + m.vertices.max(axis=0))
    half = 1.03 * float(np.linalg.norm(m.vertices - mid, axis=1).max()) or 1.0
    cx, cy = float(mid @ right), float(mid @ up)
    ax.set_xlim(cx - half, cx + half)
    ax.set_ylim(cy - half, cy + half)
    ax.set_aspect("equal")
    ax.set_title(title, fontsize=9)
    ax.tick_params(labelsize=7)
    return drawn


def mesh_picture(vertices, faces, path, *, double_sided: bool = True, config=None,
                 name: str = "mesh", defects: MeshDefects | None = None) -> Picture:
    """Draw a mesh from five views with its defects highlighted (``inspect-mesh --plot``).

    Panels ``view0`` ... ``view4`` (:data:`MESH_VIEWS`, orthographic, the mesh's own axes):
    the surface drawn back to front in grey shaded by its angle to the view, its twin
    triangles tinted blue, then, over it whether facing the viewer or not, the triangles the
    double-sided test saw from both sides (orange), open edges (red) and non-manifold edges
    (pink) of the single-sided mesh (:func:`mesh_defects`); ``text``: their counts and the
    test's verdict.

    Parameters
    ----------
    vertices : (V, 3) array_like of float
    faces : (F, 3) array_like of int
    path : path
        The PNG written.
    double_sided : bool
        Run the double-sided test (~1 s per 10k triangles at the default configuration).
    config : DoubleSidedConfig, optional
    name : str
        Shown in the title and error messages.
    defects : MeshDefects, optional
        :func:`mesh_defects` of this mesh, already computed (``inspect-mesh`` reports the
        same double-sided verdict it draws, without running the test twice);
        ``double_sided`` and ``config`` are then unused.

    Returns
    -------
    Picture
    """
    from matplotlib.patches import Patch

    m = defects if defects is not None else mesh_defects(
        vertices, faces, double_sided=double_sided, config=config, name=name)
    fig = _figure(15, 10)
    gs = fig.add_gridspec(2, 3)
    ax = {f"view{i}": fig.add_subplot(gs[i // 3, i % 3]) for i in range(5)}
    ax["text"] = fig.add_subplot(gs[1, 2])
    data = {f"view{i}": _mesh_view(ax[f"view{i}"], m, title, direction)
            for i, (title, direction) in enumerate(MESH_VIEWS)}
    r = m.double_sided
    lines = [f"{len(m.vertices)} vertices, {len(m.faces)} triangles",
             f"twin triangles (blue surface): {int(m.twin_faces.sum())} in "
             f"{m.twins.twin_sets} sets ({m.twins.opposite_sets} two-sided)",
             f"open edges (red): {len(m.open_edges)}",
             f"non-manifold edges (pink): {len(m.nonmanifold_edges)}",
             "  (edges of the single-sided mesh, twins reduced)"]
    if r is not None:
        lines += [f"double-sided test: {'REJECTED' if r.rejected else 'passed'}",
                  f"  bad triangles (orange): {r.bad_triangles} ({r.bad_tri_ratio:.4f})",
                  f"  wrong observations {r.wrong_observations} / {r.observations} "
                  f"({r.wrong_obs_ratio:.4f})"]
    else:
        lines.append("double-sided test not run")
    lines.append("bad triangles and edges are drawn over the surface (x-ray)")
    data["text"] = _text_panel(ax["text"], lines, "defects")
    ax["text"].legend(handles=[Patch(color=c, label=lab) for c, lab in (
        (0.8 * TWIN_TINT, "twin triangles (as seen)"), (BAD_COLOUR, "double-sided bad"),
        (OPEN_COLOUR, "open edges"), (NONMANIFOLD_COLOUR, "non-manifold edges"))],
        loc="lower left", fontsize=8, frameon=False)
    fig.suptitle(name, fontsize=12)
    return _save(fig, path, ax, data, {"text": "\n".join(lines)})


# ---------------------------------------------------------------------------- a build


def stats_picture(stats: dict, path) -> Picture:
    """Draw a build's statistics (``sdfprep stats --plot``; see ``docs/pictures.md``).

    Panels: ``sdf`` (histograms of sdf_hand and sdf_obj), ``outcomes`` (kept and each
    rejection reason), ``funnel`` (samples left after each filter), ``categories`` (kept
    ratio per object category), ``scale`` (per-sample ``1/r``, the scale factor marked) and
    ``seconds`` (build time per sample, by status).

    Parameters
    ----------
    stats : dict
        :func:`sdfprep.stats.compute_stats`'s result.
    path : path
        The PNG written.

    Returns
    -------
    Picture
    """
    fig = _figure(18, 9)
    gs = fig.add_gridspec(2, 3)
    names = ("sdf", "outcomes", "funnel", "categories", "scale", "seconds")
    ax = {n: fig.add_subplot(gs[i // 3, i % 3]) for i, n in enumerate(names)}
    data = {"sdf": _sdf_panel(ax["sdf"], stats),
            "outcomes": _outcome_panel(ax["outcomes"], stats),
            "funnel": _funnel_panel(ax["funnel"], stats),
            "categories": _category_panel(ax["categories"], stats),
            "scale": _scale_panel(ax["scale"], stats),
            "seconds": _seconds_panel(ax["seconds"], stats)}
    sf = (stats.get("scale") or {}).get("scale_factor")
    fig.suptitle(f"{stats['dataset']} {stats['split']}: scale factor {sf:.4f}" if sf
                 else f"{stats['dataset']} {stats['split']}", fontsize=12)
    return _save(fig, path, ax, data)


def _sdf_panel(ax, stats: dict) -> int:
    h = stats["sdf_histogram"]
    if not h.get("from_samples"):
        return _empty(ax, "no kept sample: no SDF histogram")
    edges = np.asarray(h["bin_edges_m"]) * 1e3
    for name in ("sdf_hand", "sdf_obj"):
        ax.stairs(h[name], edges, label=name)
    ax.set_xlabel("signed distance (mm), negative inside; tails clipped to the end bins",
                  fontsize=8)
    ax.set_ylabel(f"points ({h['from_samples']} samples)", fontsize=8)
    ax.legend(fontsize=8)
    ax.set_title("SDF values of the stored points", fontsize=10)
    return int(sum(1 for name in ("sdf_hand", "sdf_obj") for c in h[name] if c))


def _outcome_panel(ax, stats: dict) -> int:
    labels = ["kept"] + list(stats["reasons"])
    values = [stats["counts"]["kept"]] + list(stats["reasons"].values())
    ax.barh(labels, values, color=["#2ca02c"] + ["#d62728"] * (len(labels) - 1))
    ax.invert_yaxis()
    ax.set_xlabel("samples", fontsize=8)
    ax.tick_params(labelsize=8)
    ax.set_title("outcomes", fontsize=10)
    return int(sum(1 for v in values if v))


def _funnel_panel(ax, stats: dict) -> int:
    chain = stats.get("filter_chain")
    if not chain:
        from .filters import filter_chain, reason_key

        rejected = {reason_key(k.split(": ", 1)[1]): v for k, v in stats["reasons"].items()
                    if k.startswith("rejected: ")}
        chain = filter_chain(stats["counts"]["total"], rejected, stats["counts"]["failed"])
    labels = [str(step) for step, _ in chain]
    left = [int(n) for _, n in chain]
    bars = ax.barh(labels, left, color="#1f77b4")
    ax.bar_label(bars, labels=[str(n) for n in left], fontsize=8, padding=2)
    ax.invert_yaxis()
    ax.set_xlim(0, max(left + [1]) * 1.15)
    ax.set_xlabel("samples left", fontsize=8)
    ax.tick_params(labelsize=8)
    ax.set_title("filter funnel: samples left after each filter", fontsize=10)
    return int(sum(1 for n in left if n))


def _category_panel(ax, stats: dict) -> int:
    cat = stats.get("categories") or {}
    by = cat.get("by_category") or {}
    rows = [(name, c) for name, c in by.items()]
    missing = cat.get("not_recorded") or {}
    if sum(missing.values()):
        rows.append(("category not recorded", missing))
    if not rows:
        return _empty(ax, "no object category recorded")
    labels = [name for name, _ in rows]
    total = np.array([sum(c.values()) for _, c in rows], float)
    kept = np.array([c.get("kept", 0) for _, c in rows], float)
    ratio = np.divide(kept, total, out=np.zeros_like(kept), where=total > 0)
    bars = ax.barh(labels, ratio, color="#2ca02c")
    ax.bar_label(bars, labels=[f"{int(k)}/{int(t)}" for k, t in zip(kept, total, strict=True)],
                 fontsize=8, padding=2)
    ax.invert_yaxis()
    ax.set_xlim(0, 1.2)
    ax.set_xlabel("kept / samples of the category (kept, rejected and failed)", fontsize=8)
    ax.tick_params(labelsize=8)
    source = cat.get("source", "")
    ax.set_title("kept ratio per object category" + (
        "\n(old manifest: rejected samples' categories not recorded)"
        if source and source != "manifest" else ""), fontsize=10)
    return len(rows)


def _scale_panel(ax, stats: dict) -> int:
    h = stats.get("scale_histogram") or {}
    if not h.get("counts"):
        return _empty(ax, "no kept sample: no per-sample scale")
    ax.stairs(h["counts"], h["bin_edges"], fill=True, color="#9467bd", alpha=0.7)
    sf = (stats.get("scale") or {}).get("scale_factor")
    if sf:
        ax.axvline(sf, color="#d62728", ls="--", lw=1.5,
                   label=f"scale factor {sf:.4f} (= min 1/r)")
        ax.legend(fontsize=8)
    ax.set_xlabel("per-sample 1 / r (1/m); r = largest wrist distance of an inside point",
                  fontsize=8)
    ax.set_ylabel(f"kept samples ({h.get('samples', 0)})", fontsize=8)
    ax.tick_params(labelsize=8)
    ax.set_title("per-sample scale 1/r", fontsize=10)
    return int(sum(1 for c in h["counts"] if c))


def _seconds_panel(ax, stats: dict) -> int:
    h = stats.get("seconds_histogram") or {}
    if not h.get("bin_edges"):
        return _empty(ax, "no build time recorded")
    n = 0
    for status, colour in (("kept", "#2ca02c"), ("rejected", "#d62728"),
                           ("failed", "#7f7f7f")):
        counts = h["counts"].get(status) or []
        if sum(counts):
            ax.stairs(counts, h["bin_edges"], label=status, color=colour, lw=1.5)
            n += sum(1 for c in counts if c)
    ax.legend(fontsize=8)
    ax.set_xlabel("build time per sample (s)", fontsize=8)
    ax.set_ylabel("samples", fontsize=8)
    ax.tick_params(labelsize=8)
    ax.set_title("build time per sample", fontsize=10)
    return n
