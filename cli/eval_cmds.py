"""``sdfprep evaluate``: the AlignSDF metrics of reconstructed meshes (thin: the library is
:mod:`sdfprep.train.evaluate`; errors reach :func:`sdfprep.cli.main.main`'s boundary)."""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import click

from sdfprep.tolerances import METRIC_SURFACE_POINTS, METRIC_VOXEL_SIZE_M

log = logging.getLogger("sdfprep.cli")


def _build_identity(build_dir: Path) -> dict:
    """``dataset``, ``split`` and ``reader_options`` of a build (its ``build.json``)."""
    from sdfprep.store.records import read_build_json

    d = read_build_json(build_dir / "build.json")
    return {"dataset": d["dataset"], "split": d["split"],
            "reader_options": dict(d.get("reader_options") or {})}


def _ground_truth(build_dir: Path, gt_dir, obman_root, shapenet_root, dexycb_root, mano_root):
    """What the ground-truth meshes are read from: a directory, the build's dataset reader,
    or None."""
    given = [name for name, v in (("--gt", gt_dir), ("--obman-root", obman_root),
                                  ("--dexycb-root", dexycb_root)) if v]
    if len(given) > 1:
        raise click.UsageError(f"give one source of ground-truth meshes, not {given}")
    if gt_dir:
        return gt_dir
    if not (obman_root or dexycb_root):
        return None
    ident = _build_identity(build_dir)
    if not mano_root:
        raise click.UsageError("--mano-root is needed to read the ground truth from the dataset")
    if obman_root:
        if ident["dataset"] != "obman":
            raise click.UsageError(f"--obman-root given for a {ident['dataset']} build")
        if not shapenet_root:
            raise click.UsageError("--obman-root needs --shapenet-root")
        from sdfprep.datasets.obman import ObManConfig, ObManReader

        return ObManReader(ObManConfig(obman_root=obman_root, shapenet_root=shapenet_root,
                                       mano_root=mano_root, split=ident["split"],
                                       **_config_options(ObManConfig, ident)))
    if ident["dataset"] != "dexycb":
        raise click.UsageError(f"--dexycb-root given for a {ident['dataset']} build")
    from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader

    setup, _, subset = ident["split"].partition("_")
    return DexYCBReader(DexYCBConfig(dexycb_root=dexycb_root, mano_root=mano_root,
                                     setup=setup, subset=subset,
                                     **_config_options(DexYCBConfig, ident)))


def _config_options(config_cls, ident: dict) -> dict:
    """The build's recorded reader options that are fields of the reader's config (so the
    ground truth is read with the options the build used: sides, wrist cap, ...)."""
    import dataclasses

    names = {f.name for f in dataclasses.fields(config_cls)}
    return {k: (tuple(v) if isinstance(v, list) else v)
            for k, v in ident["reader_options"].items() if k in names}


class _Bar:
    """A progress bar on a terminal, nothing otherwise."""

    def __init__(self):
        self.bar = None

    def __call__(self, done: int, total: int) -> None:
        if not sys.stderr.isatty():
            return
        if self.bar is None:
            from tqdm import tqdm

            self.bar = tqdm(total=total, desc="evaluate", unit="sample")
        self.bar.n = done
        self.bar.refresh()

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def _fmt(v) -> str:
    return "n/a" if v is None else f"{v:.4g}"


@click.command("evaluate")
@click.argument("meshes_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--build", "build_dir", required=True, type=click.Path(exists=True, file_okay=False),
              help="The sdfprep build of the evaluated split (stored joints, wrist, object "
                   "translation).")
@click.option("--gt", "gt_dir", type=click.Path(exists=True, file_okay=False), default=None,
              help="Ground-truth meshes <id>_hand.ply / <id>_obj.ply (or .obj), camera frame, "
                   "metres. Or read them from the dataset with the roots below.")
@click.option("--obman-root", type=click.Path(exists=True, file_okay=False), default=None,
              help="Read the ground-truth meshes from ObMan (with --shapenet-root, --mano-root).")
@click.option("--shapenet-root", type=click.Path(exists=True, file_okay=False), default=None)
@click.option("--dexycb-root", type=click.Path(exists=True, file_okay=False), default=None,
              help="Read the ground-truth meshes from DexYCB (with --mano-root).")
@click.option("--mano-root", type=click.Path(exists=True), default=None)
@click.option("--points", "n_points", type=int, default=METRIC_SURFACE_POINTS, show_default=True,
              help="Points sampled per mesh for the chamfer distances.")
@click.option("--seed", type=int, default=0, show_default=True, help="Surface-sampling seed.")
@click.option("--voxel-mm", type=float, default=METRIC_VOXEL_SIZE_M * 1e3, show_default=True,
              help="Voxel edge of the intersection volume, mm.")
@click.option("--limit", type=int, default=None, help="Only the first N kept samples.")
@click.option("--workers", type=int, default=1, show_default=True, help="Processes.")
@click.option("--out", "out_file", type=click.Path(dir_okay=False), default=None,
              help="The JSON written (per-sample rows and summary). [default: "
                   "MESHES_DIR/metrics.json]")
@click.option("--protocol", type=click.Choice(["sdfprep", "alignsdf", "gsdf"]),
              default="sdfprep", show_default=True,
              help="Whose conventions: sdfprep (the papers' definitions, exact: Hse/Hve "
                   "fitted by chamfer ICP, Ose with the hand's fit, Ote of the vertex "
                   "centroid, Pd sign x distance, Iv always); alignsdf (its evaluate.py: "
                   "ICP_T_S, trimesh ICP for Hve, Ose with the object's own fit, Ote of the "
                   "model origin); gsdf (its _evaluate and eval_contact.py: no alignment, "
                   "Hje in the camera frame, Ote of obj_center_3d, Pd with libigl's "
                   "(1 - 2w) x distance, Pd/Iv only when a hand vertex is inside). F-scores "
                   "(gSDF's, unaligned) under all three. docs/train.md, 'Protocols'.")
def evaluate_cmd(meshes_dir, build_dir, gt_dir, obman_root, shapenet_root, dexycb_root,
                 mano_root, n_points, seed, voxel_mm, limit, workers, out_file,
                 protocol) -> None:
    """AlignSDF's metrics (Hse, Hve, Ose, Hje, Ote, Cr, Pd, Iv) and gSDF's F-scores of
    reconstructed meshes."""
    from sdfprep._files import atomic_write_json
    from sdfprep.train.evaluate import evaluate_meshes

    gt = _ground_truth(Path(build_dir), gt_dir, obman_root, shapenet_root, dexycb_root,
                       mano_root)
    bar = _Bar()
    try:
        result = evaluate_meshes(meshes_dir, build_dir, ground_truth=gt, n_points=n_points,
                                 seed=seed, voxel_size=voxel_mm / 1e3, limit=limit,
                                 workers=workers, progress=bar, protocol=protocol)
    finally:
        bar.close()
    out = Path(out_file) if out_file else Path(meshes_dir) / "metrics.json"
    atomic_write_json(out, result, indent=1)
    n = len(result["samples"])
    click.echo(f"{result['dataset']} {result['split']}: {n} samples evaluated "
               f"(protocol {protocol})")
    click.echo(f"  {'metric':<10} {'value':>10}  {'unit':<5} statistic (samples, missing)")
    for v in result["summary"].values():
        click.echo(f"  {v['name']:<10} {_fmt(v['value']):>10}  {v['unit']:<5} {v['statistic']} "
                   f"({v['n']}, {v['missing']} missing)")
    for note in result["notes"]:
        click.echo(f"  note: {note}")
    click.echo(f"  wrote {out}")


@click.command("reconstruct")
@click.argument("run_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--build", "build_dir", required=True,
              type=click.Path(exists=True, file_okay=False),
              help="The build to reconstruct (a test split); its stored wrist places the "
                   "meshes in the camera frame.")
@click.option("--out", "out_dir", required=True, type=click.Path(file_okay=False),
              help="Folder for <id>_hand.<fmt>, <id>_obj.<fmt> and <id>_pred.json.")
@click.option("--resolution", type=click.IntRange(3, 1024), default=128, show_default=True,
              help="Marching-cubes grid points per axis.")
@click.option("--bound", type=float, default=1.0, show_default=True,
              help="Half-width of the grid cube in network units (the build's inside points "
                   "lie within 0.5).")
@click.option("--format", "fmt", type=click.Choice(["ply", "obj"]), default="ply",
              show_default=True)
@click.option("--limit", type=int, default=None, help="Only the first N kept samples.")
@click.option("--device", default="cpu", show_default=True, help="cpu, cuda, cuda:1, ...")
@click.option("--checkpoint", default="latest", show_default=True,
              help="latest, an epoch number, or a checkpoint file.")
def reconstruct_cmd(run_dir, build_dir, out_dir, resolution, bound, fmt, limit, device,
                    checkpoint) -> None:
    """Meshes of a trained run's hand and object SDFs on every kept sample of a build."""
    from sdfprep.train.reconstruct import reconstruct_run

    bar = None
    try:
        from tqdm import tqdm

        bar = tqdm(desc="reconstruct", unit="sample", file=sys.stderr, leave=False)
    except ImportError:  # tqdm is a dependency; a bare environment still works
        pass

    def progress(done, total):
        if bar is not None:
            bar.total = total
            bar.update(done - bar.n)

    try:
        r = reconstruct_run(run_dir, build_dir, out_dir, resolution=resolution, bound=bound,
                            fmt=fmt, limit=limit, device=device, checkpoint=checkpoint,
                            progress=progress)
    finally:
        if bar is not None:
            bar.close()
    click.echo(f"reconstructed {r['samples']} samples: {r['hand_meshes']} hand and "
               f"{r['object_meshes']} object meshes in {r['out_dir']} (scale factor "
               f"{r['scale_factor']:.4f}); next: sdfprep evaluate {r['out_dir']} --build "
               f"{build_dir}")
