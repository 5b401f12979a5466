"""``sdfprep`` command-line front end.

Thin by design: parse options, set up logging and progress, call the library, and turn
:class:`sdfprep.SdfprepError` into a one-line message and an exit code (one error boundary,
in :func:`main`). Everything else lives in the ``sdfprep`` package.
"""

from __future__ import annotations

import json
import logging
import sys
from pathlib import Path

import click

import sdfprep
from sdfprep.errors import SdfprepError
from sdfprep.pipeline.config import BuildConfig
from sdfprep.tolerances import CONTACT_THRESHOLD_M

from .eval_cmds import evaluate_cmd, reconstruct_cmd
from .show_cmds import show_cmd
from .train_cmds import train as train_cmd

#: Option defaults come from the config dataclass (one place).
_BUILD_DEFAULTS = BuildConfig()

log = logging.getLogger("sdfprep.cli")


def _setup_logging(verbose: int, quiet: bool, log_file: str | None) -> None:
    level = logging.WARNING if quiet else (logging.DEBUG if verbose > 1 else logging.INFO)
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_file:
        handlers.append(logging.FileHandler(log_file))
    logging.basicConfig(level=level, handlers=handlers, force=True,
                        format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    if verbose < 2:  # third-party chatter stays at warnings unless -vv
        for name in ("trimesh", "h5py"):
            logging.getLogger(name).setLevel(logging.WARNING)


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(sdfprep.__version__, prog_name="sdfprep")
@click.option("-v", "--verbose", count=True, help="More log output (-vv for debug).")
@click.option("-q", "--quiet", is_flag=True, help="Only warnings and errors.")
@click.option("--log-file", type=click.Path(dir_okay=False), default=None,
              help="Also write the log to this file.")
def cli(verbose: int, quiet: bool, log_file: str | None) -> None:
    """Turn hand-object datasets into signed-distance training data, on the CPU."""
    _setup_logging(verbose, quiet, log_file)


@cli.command()
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default="demo_out",
              show_default=True, help="Where the synthetic tree (data/) and build (build/) go.")
@click.option("--samples", type=int, default=24, show_default=True,
              help="Synthetic ObMan samples to generate and build.")
@click.option("--workers", type=int, default=2, show_default=True,
              help="Worker processes for the build.")
@click.option("--seed", type=int, default=0, show_default=True)
def demo(out_dir: str, samples: int, workers: int, seed: int) -> None:
    """Generate a small synthetic ObMan tree, run build-obman and stats on it."""
    from sdfprep.demo import run_demo

    progress = _Progress("demo obman train")
    try:
        result = run_demo(out_dir, n_samples=samples, workers=workers, seed=seed,
                          progress=progress)
    finally:
        progress.close()
    click.echo(f"synthetic ObMan tree (real layout): {result['data']}")
    click.echo(f"build-obman output:                 {result['build']}")
    _print_stats(result["stats"])
    if result.get("card"):
        click.echo(f"sample card:                        {result['card']}")
        click.echo(f"statistics plot:                    {result['stats_plot']}")
    else:
        click.echo(f"pictures skipped: {result.get('pictures_skipped')}")
    click.echo("next: sdfprep stats " + result["build"] + " --check;  shard schema: docs/format.md")
    if not result["stats"]["check"]["ok"] or result["report"].failed:
        raise _CheckFailed(len(result["stats"]["check"]["problems"]) + result["report"].failed)


@cli.command("inspect-mesh")
@click.argument("mesh_file", type=click.Path(exists=True, dir_okay=False))
@click.option("--no-double-sided", is_flag=True, help="Skip the double-sided test.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Also write a PNG of the mesh from five views with its open and "
                   "non-manifold edges, twin triangles and double-sided bad triangles "
                   "(needs matplotlib; docs/pictures.md).")
def inspect_mesh(mesh_file: str, no_double_sided: bool, as_json: bool,
                 plot: str | None) -> None:
    """Topology, twin faces, sign method and double-sided verdict of one mesh file."""
    from sdfprep.geometry.report import mesh_report
    from sdfprep.io_mesh import load_mesh_file

    # A file name is bytes and need not be UTF-8: Python passes undecodable bytes on as lone
    # surrogates (b"\xff" -> "\udcff"), which no UTF-8 output can encode (click.echo raised
    # UnicodeEncodeError). Shown (text, JSON, error messages) with them escaped:
    # "mesh_\xff.obj"; the file is opened by its real name.
    def shown(text: str) -> str:
        return text.encode(sys.getfilesystemencoding(), "surrogateescape").decode(
            sys.getfilesystemencoding(), "backslashreplace")

    name = shown(mesh_file)
    try:
        v, f = load_mesh_file(mesh_file)
        drawn = None
        if plot:  # the picture's double-sided test is the report's: run it once
            from sdfprep.pictures import mesh_defects, mesh_picture

            defects = mesh_defects(v, f, double_sided=not no_double_sided, name=name)
            mesh_picture(v, f, plot, name=name, defects=defects)
            drawn = defects.double_sided
        report = {"file": name, **mesh_report(v, f, double_sided=not no_double_sided,
                                               name=name, double_sided_result=drawn)}
    except SdfprepError as exc:  # printed by main(): the message names the file as given
        exc.args = (shown(str(exc)),)
        raise
    if plot:  # on stderr: --json keeps stdout pure JSON
        click.echo(f"wrote {shown(plot)}", err=True)
    if as_json:
        click.echo(json.dumps(report, indent=2))
        return
    for k, val in report.items():
        if isinstance(val, dict):
            click.echo(f"{k}:")
            for k2, v2 in val.items():
                click.echo(f"{k2:>24}: {v2}")
        else:
            click.echo(f"{k:>24}: {val}")


class _Progress:
    """A progress bar on a terminal; otherwise a log line at most every 15 seconds."""

    def __init__(self, label: str):
        self.label = label
        self.bar = None
        self.last = 0.0
        self.tty = sys.stderr.isatty()

    def __call__(self, done: int, total: int, counts: dict) -> None:
        import time

        text = f"kept {counts['kept']}, rejected {counts['rejected']}, failed {counts['failed']}"
        if self.tty:
            if self.bar is None:
                from tqdm import tqdm

                self.bar = tqdm(total=total, desc=self.label, unit="sample", initial=done)
            self.bar.n = done
            self.bar.set_postfix_str(text)
            self.bar.refresh()
        elif time.monotonic() - self.last > 15 or done == total:
            self.last = time.monotonic()
            log.info("%s: %d/%d samples (%s)", self.label, done, total, text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()


def build_options(fn):
    """Options shared by every build command (the storage and engine settings).

    Defaults come from the config dataclasses (:class:`~sdfprep.pipeline.config.BuildConfig`,
    :class:`~sdfprep.geometry.double_sided.DoubleSidedConfig`), the one place they are set.
    """
    from sdfprep.pipeline.config import COMPRESSIONS, PRECISIONS, BuildConfig

    d = BuildConfig()
    opts = [
        click.option("--out", "out_dir", default=None, type=click.Path(file_okay=False),
                     help="Output directory (shards, manifest, scale factors). Required "
                          "unless --dry-run."),
        click.option("--workers", type=int, default=1, show_default=True,
                     help="Worker processes, one native thread each."),
        click.option("--limit", type=int, default=None,
                     help="Only the first N samples of the split (default: all)."),
        click.option("--seed", type=int, default=d.seed, show_default=True,
                     help="Base seed; each sample's points are seeded from it and its id."),
        click.option("--shard-size", type=int, default=d.shard_size, show_default=True,
                     help="Input samples per shard file (the unit of resume)."),
        click.option("--compression", type=click.Choice(COMPRESSIONS),
                     default=d.compression, show_default=True,
                     help="HDF5 filter of the point arrays."),
        click.option("--precision", type=click.Choice(PRECISIONS),
                     default=d.precision, show_default=True,
                     help="Points and SDFs: float32 rounded to 1 um (scale-offset filter), "
                          "lossless float32, or float16 (~0.1 mm)."),
        click.option("--no-images", is_flag=True,
                     help="Do not embed the images in the shards."),
        click.option("--keep-double-sided", is_flag=True,
                     help="Keep samples that fail the double-sided test (still recorded)."),
        click.option("--double-sided-views", type=int, default=d.double_sided.views,
                     show_default=True, help="Views of the double-sided test (Fibonacci sphere)."),
        click.option("--double-sided-resolution", type=int, default=d.double_sided.resolution,
                     show_default=True, help="Rays per view side of the double-sided test."),
        click.option("--min-inside-fraction", type=float, default=d.min_inside_fraction,
                     show_default=True,
                     help="Reject a sample when fewer than this fraction of the points drawn "
                          "near a mesh's surface are inside it (no mesh without an inside)."),
        click.option("--ids", "ids_file", default=None,
                     type=click.Path(exists=True, dir_okay=False),
                     help="Build exactly the samples of a published id list (AlignSDF "
                          "experiments/splits/*.json or input/*.json, gSDF splits/*.json, or "
                          "a text file of ids). A listed sample a filter would reject is "
                          "built anyway and flagged in the manifest with that filter."),
        click.option("--wrist-cap", type=click.Choice(["reference", "single_fan"]),
                     default="reference", show_default=True,
                     help="How the MANO hand's wrist is closed: the reference's two fans "
                          "from loop vertices 122 and 215 (AlignSDF/gSDF), or sdfprep's "
                          "earlier single fan (docs/mano.md)."),
        click.option("--hand-labels", default=None, type=click.Path(exists=True,
                                                                      dir_okay=False),
                     help="Your copy of the reference's face2label_sealed.npy (hand-part "
                          "labels per face); default: labels from MANO's skinning weights."),
        click.option("--no-plausibility-check", is_flag=True,
                     help="Keep samples whose dataset wrist joint disagrees with the wrist of "
                          "their own MANO hand (ObMan > 5 mm, DexYCB > 1 mm); rejected as "
                          "implausible_hand by default."),
        click.option("--overwrite", is_flag=True,
                     help="Replace an output built with a different configuration."),
        click.option("--no-verify", is_flag=True,
                     help="Reuse finished shards without re-hashing them."),
        click.option("--retry-failed", is_flag=True,
                     help="Rebuild finished shards that recorded failed samples (after fixing "
                          "their inputs)."),
        click.option("--scheduler", default=None, metavar="ADDRESS",
                     help="Run the shard tasks on this Dask scheduler (tcp://host:8786) "
                          "instead of local processes; needs sdfprep[cluster]. See "
                          "docs/cluster.md."),
        click.option("--scheduler-file", default=None, type=click.Path(dir_okay=False),
                     help="Dask scheduler file on a shared filesystem (instead of "
                          "--scheduler)."),
    ]
    for opt in reversed(opts):
        fn = opt(fn)
    return fn


def _build_config(kw: dict, **extra):
    from sdfprep.geometry.double_sided import DoubleSidedConfig
    from sdfprep.pipeline.config import BuildConfig

    return BuildConfig(
        seed=kw["seed"], shard_size=kw["shard_size"], compression=kw["compression"],
        precision=kw["precision"], embed_images=not kw["no_images"],
        reject_double_sided=not kw["keep_double_sided"],
        min_inside_fraction=kw["min_inside_fraction"],
        check_plausibility=not kw["no_plausibility_check"],
        flag_only=bool(kw["ids_file"]),
        double_sided=DoubleSidedConfig(views=kw["double_sided_views"],
                                       resolution=kw["double_sided_resolution"]),
        **extra)


def _run(reader, config, kw: dict):
    from sdfprep.pipeline.run import run_build
    from sdfprep.store import Manifest

    if not kw["out_dir"]:
        raise click.UsageError("--out is required")
    id_list = _id_list(reader, kw)
    progress = _Progress(f"{reader.dataset} {reader.split}")
    try:
        report = run_build(reader, config, kw["out_dir"], workers=kw["workers"],
                           limit=kw["limit"], id_list=id_list, overwrite=kw["overwrite"],
                           verify=not kw["no_verify"], progress=progress,
                           retry_failed=kw["retry_failed"],
                           scheduler=kw["scheduler"],
                           scheduler_file=kw["scheduler_file"])
    finally:
        progress.close()
    rej = ", ".join(f"{k} {v}" for k, v in sorted(report.rejected.items())) or "none"
    click.echo(f"{reader.dataset} {reader.split}: {report.total} samples -> kept {report.kept}, "
               f"rejected {report.n_rejected} ({rej}), failed {report.failed}")
    sf = f"{report.scale_factor:.4f}" if report.scale_factor else "n/a (nothing kept)"
    click.echo(f"  scale factor {sf}; shards built {report.shards_built}, reused "
               f"{report.shards_reused}; {report.seconds:.1f} s -> {report.out_dir}")
    chain = Manifest.load(report.out_dir).filter_chain
    click.echo("  filter chain: " + " -> ".join(f"{k} {v}" for k, v in chain))
    if report.failed:
        for sid, why in report.failures[:5]:
            click.echo(f"  failed {sid}: {why}", err=True)
        raise _BuildFailed(report.failed, report.out_dir)
    return report


def _id_list(reader, kw: dict):
    """The ``--ids`` list, DexYCB keys resolved to toolkit indices; None without it."""
    if not kw.get("ids_file"):
        return None
    from sdfprep.datasets.idlists import read_id_list, resolve_dexycb_keys

    listed = read_id_list(kw["ids_file"])
    if listed.kind == "dexycb_key":
        listed, unknown = resolve_dexycb_keys(listed, reader.index())
        if unknown:
            click.echo(f"  {len(unknown)} listed key(s) name no frame of this split, e.g. "
                       f"{unknown[0]}", err=True)
    return listed


class _BuildFailed(SdfprepError):
    exit_code = 1

    def __init__(self, n: int, out_dir: str):
        super().__init__(f"{n} sample(s) failed; the rest is built. Every failure and its "
                         f"reason is in {out_dir}/manifest.json; rerun to resume.")


@cli.command("build-obman")
@click.option("--obman-root", required=True, type=click.Path(exists=True, file_okay=False),
              help="ObMan folder holding train/ val/ test/.")
@click.option("--shapenet-root", required=True, type=click.Path(exists=True, file_okay=False),
              help="ShapeNetCore.v2 folder (<synset>/<model>/models/model_normalized.obj).")
@click.option("--mano-root", required=True, type=click.Path(exists=True),
              help="Folder with MANO_RIGHT.pkl (or the file itself).")
@click.option("--split", type=click.Choice(["train", "val", "test"]), default="train",
              show_default=True)
@build_options
def build_obman(obman_root, shapenet_root, mano_root, split, **kw) -> None:
    """Build ObMan SDF shards (double-sided objects dropped, 40,000 points per sample)."""
    from sdfprep.datasets.obman import ObManConfig, ObManReader

    reader = ObManReader(ObManConfig(obman_root=obman_root, shapenet_root=shapenet_root,
                                     mano_root=mano_root, split=split,
                                     wrist_cap=kw["wrist_cap"], hand_labels=kw["hand_labels"]))
    _run(reader, _build_config(kw), kw)


@cli.command("build-dexycb")
@click.option("--dexycb-root", required=True, type=click.Path(exists=True, file_okay=False),
              help="DexYCB folder ($DEX_YCB_DIR: subject folders, calibration/, models/).")
@click.option("--mano-root", required=True, type=click.Path(exists=True),
              help="Folder with MANO_RIGHT.pkl and MANO_LEFT.pkl.")
@click.option("--split", "setup", type=click.Choice(["S0", "S1", "S2", "S3"], case_sensitive=False),
              default="S0", show_default=True,
              help="Official setup: S0 = all subjects/cameras/sequences (the paper's), S1 "
                   "unseen subjects, S2 unseen views, S3 unseen grasped objects.")
@click.option("--subset", type=click.Choice(["train", "val", "test"]), default="train",
              show_default=True)
@click.option("--sides", type=click.Choice(["right", "left", "both"]), default="right",
              show_default=True, help="Which hands to keep (the paper: right).")
@click.option("--contact-rule", type=click.Choice(["vertex", "mesh"]),
              default=_BUILD_DEFAULTS.contact_rule, show_default=True,
              help="vertex: KD-tree vertex-to-vertex distance (what produced the released "
                   "AlignSDF/gSDF id lists, hence the default); mesh: python-fcl mesh-to-mesh "
                   "distance (the paper's sentence). --dry-run prints the counts of both.")
@click.option("--contact-threshold-mm", type=float, default=CONTACT_THRESHOLD_M * 1e3,
              show_default=True,
              help="Keep a frame when hand and object are at most this far apart.")
@click.option("--dry-run", is_flag=True,
              help="Only list the split and print the count after each filter (no sampling).")
@click.option("--export-ids", type=click.Path(dir_okay=False), default=None,
              help="Write the kept ids as a JSON list of 8-digit toolkit indices.")
@click.option("--frame-step", type=click.IntRange(1, 1000), default=1, show_default=True,
              help="Keep every N-th frame of each sequence and camera (gSDF's S0 lists: 5).")
@click.option("--non-strict", is_flag=True,
              help="Accept a tree without the official 10 x 100 sequences (indices are then "
                   "not the toolkit's).")
@build_options
def build_dexycb(dexycb_root, mano_root, setup, subset, sides, contact_rule,
                 contact_threshold_mm, dry_run, export_ids, frame_step, non_strict,
                 **kw) -> None:
    """Build DexYCB SDF shards of an official split (right hands, 5 mm contact by default)."""
    from sdfprep.datasets.dexycb import DexYCBConfig, DexYCBReader, count_filters, export_id_list

    side_tuple = ("right", "left") if sides == "both" else (sides,)
    reader = DexYCBReader(DexYCBConfig(dexycb_root=dexycb_root, mano_root=mano_root,
                                       setup=setup.lower(), subset=subset, sides=side_tuple,
                                       strict=not non_strict, frame_step=frame_step,
                                       wrist_cap=kw["wrist_cap"],
                                       hand_labels=kw["hand_labels"]))
    threshold = contact_threshold_mm / 1000.0
    if dry_run:
        ids = reader.sample_ids()
        if kw["limit"] is not None:
            ids = ids[:kw["limit"]]
        fc = count_filters(reader, contact_rule=contact_rule, threshold=threshold,
                           workers=kw["workers"], sample_ids=ids,
                           plausibility=not kw["no_plausibility_check"])
        click.echo(f"DexYCB {reader.split} (dry run): " +
                   " -> ".join(f"{k} {v}" for k, v in fc.chain()))
        if fc.errors:
            click.echo(f"  {fc.errors} sample(s) could not be read (see the log)", err=True)
        other = "vertex" if contact_rule == "mesh" else "mesh"
        click.echo(f"  with --contact-rule {other}: {len(fc.kept_ids_under(other))} kept")
        listed = _id_list(reader, kw)
        if listed is not None:
            kept, names = set(fc.kept_ids), set(listed.ids)
            click.echo(f"  id list {listed.path} ({len(names)} ids): {len(kept & names)} "
                       f"listed and kept, {len(names - kept)} listed but not kept, "
                       f"{len(kept - names)} kept but not listed")
        if export_ids:
            click.echo(f"  wrote {export_id_list(fc.kept_ids, export_ids)}")
        return
    config = _build_config(kw, contact_threshold=threshold, contact_rule=contact_rule)
    report = _run(reader, config, kw)
    from sdfprep.store import Manifest

    kept = [sid for sid, _, _ in Manifest.load(report.out_dir).kept()]
    path = export_id_list(kept, export_ids or Path(report.out_dir) / f"{reader.split}_ids.json")
    click.echo(f"  kept ids: {path}")


@cli.command()
@click.argument("out_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--json", "as_json", is_flag=True, help="Print JSON.")
@click.option("--plot", type=click.Path(dir_okay=False), default=None,
              help="Write a PNG of the distributions (needs matplotlib).")
@click.option("--check", is_flag=True,
              help="Verify every shard (opens, hash matches, counts add up); exit 1 if not.")
@click.option("--max-samples", type=int, default=200, show_default=True,
              help="Kept samples read for the SDF histograms.")
def stats(out_dir, as_json, plot, check, max_samples) -> None:
    """What a build produced: counts per filter, SDFs, scale factor, bytes, time."""
    from sdfprep.stats import compute_stats, plot_stats

    s = compute_stats(out_dir, max_samples=max_samples, check=check)
    if plot:
        plot_stats(s, plot)
    if as_json:
        click.echo(json.dumps(s, indent=2))
    else:
        _print_stats(s)
    if check and not s["check"]["ok"]:
        raise _CheckFailed(len(s["check"]["problems"]))


class _CheckFailed(SdfprepError):
    exit_code = 1

    def __init__(self, n: int):
        super().__init__(f"output check found {n} problem(s)")


def _print_stats(s: dict) -> None:
    c = s["counts"]
    click.echo(f"{s['dataset']} {s['split']} ({s['out_dir']}), sdfprep {s['sdfprep_version']}, "
               f"config {s['config_hash'][:12]}")
    if "filter_chain" in s:
        click.echo("  filter chain: " + " -> ".join(f"{k} {v}" for k, v in s["filter_chain"]))
    click.echo(f"  samples: {c['total']} total, {c['kept']} kept, {c['rejected']} rejected, "
               f"{c['failed']} failed")
    for k, v in sorted(s["reasons"].items()):
        click.echo(f"    {k}: {v}   e.g. {s['reason_examples'][k][:100]}")
    p = s["points"]
    click.echo(f"  points per sample {s['points_per_sample']:.0f}: hand +{p['hand_pos']} "
               f"-{p['hand_neg']}, object +{p['obj_pos']} -{p['obj_neg']} (all samples)")
    for k, v in s["sign_methods"].items():
        click.echo(f"  sign method {k}: {v} samples")
    tw = s.get("twins") or {}
    if tw.get("samples_recorded"):
        inside = tw["min_object_inside_fraction"]
        click.echo(f"  twin faces: {tw['samples_with_two_sided_objects']} kept samples had "
                   f"two-sided objects ({tw['object_twin_sets']} twin sets, "
                   f"{tw['object_faces_reoriented']} faces turned outwards, "
                   f"{tw['object_faces_dropped']} dropped); smallest object inside fraction "
                   + (f"{100 * inside:.1f} %" if inside is not None else "n/a"))
    sc = s.get("scale") or {}
    if sc.get("scale_factor"):
        q = sc["per_sample_scale_quantiles"]
        click.echo(f"  scale factor {sc['scale_factor']:.4f} (max inside radius "
                   f"{sc['max_inside_radius_m'] * 1e3:.1f} mm); per-sample 1/r: min {q['q0']:.3f},"
                   f" 1% {q['q0.01']:.3f}, median {q['q0.5']:.3f}")
    ss = s.get("scale_setters") or {}
    if ss.get("ratio_to_paper"):
        click.echo(f"  the paper's factor for {s['dataset']} is {ss['paper_scale_factor']:.4f}: "
                   f"this build's is {100 * (ss['ratio_to_paper'] - 1):+.1f} % from it")
    setters = ss.get("largest") or []
    if setters:
        click.echo("  set by: " + ", ".join(f"{r['id']} ({r['inside_radius_m'] * 1e3:.1f} mm)"
                                            for r in setters[:3])
                   + ("   WARNING: the largest is an outlier ("
                      + s["scale_setters"]["outlier_rule"] + "); look at that sample"
                      if s["scale_setters"]["outlier"] else ""))
    for name, label in (("wrist_discrepancy_m", "dataset wrist vs MANO wrist"),
                        ("mano_fit_error_m", "MANO fit residual")):
        a = (s.get("annotations") or {}).get(name) or {}
        if a:
            click.echo(f"  {label}: median {a['median'] * 1e3:.3f} mm, 99% "
                       f"{a['q0.99'] * 1e3:.3f} mm, max {a['max'] * 1e3:.3f} mm")
    warned = (s.get("annotations") or {}).get("warnings") or {}
    if warned:
        click.echo("  first-run warnings: " + ", ".join(f"{k} {v} samples"
                                                       for k, v in warned.items()))
    il = s.get("id_list")
    if il:
        flagged = ", ".join(f"{k} {v}" for k, v in il["listed_but_filters_would_reject"].items())
        rejected = ", ".join(f"{k} {v}" for k, v in il["listed_and_rejected"].items())
        click.echo(f"  id list {il['list']} ({il['form']}, {il['listed']} ids): "
                   f"{il['listed_and_kept']} kept as sdfprep's filters would; built though a "
                   f"filter would reject: {flagged or 'none'}; rejected: {rejected or 'none'}; "
                   f"not in the split: {il['not_in_split']}")
    b = s["bytes"]
    click.echo(f"  bytes: {b['shards'] / 1e6:.1f} MB in {b['shards_count']} shards, "
               f"{b['per_kept_sample'] / 1e6:.3f} MB per kept sample")
    t = s["seconds_per_sample"]
    if t:
        click.echo(f"  build time per sample: mean {t['mean']:.2f} s, median {t['median']:.2f} s")
    if "check" in s:
        ch = s["check"]
        click.echo(f"  check: {'OK' if ch['ok'] else 'FAILED'} ({ch['shards_checked']} shards)")
        for prob in ch["problems"][:20]:
            click.echo(f"    {prob}")


@cli.command("export")
@click.argument("out_dir", type=click.Path(exists=True, file_okay=False))
@click.option("--format", "fmt", type=click.Choice(["alignsdf", "gsdf-lmdb", "gsdf"]),
              default="alignsdf", show_default=True,
              help="alignsdf: sdf_hand/, sdf_obj/, norm/, meta/, rgb/ and split JSON (also what "
                   "Grasping Field reads); gsdf-lmdb: gSDF's LMDB packing (needs lmdb); gsdf: "
                   "gSDF's datasets/<dataset>/ folder as its loaders open it (annotation "
                   "file, split file, SDF files and LMDBs, images; needs lmdb).")
@click.option("--to", "to_dir", type=click.Path(file_okay=False), required=True,
              help="The reference's data/<dataset>/<split> folder (gsdf: gSDF's "
                   "datasets/<dataset> folder).")
@click.option("--no-images", is_flag=True,
              help="Do not write rgb/<id>.jpg (alignsdf) or the images (gsdf).")
@click.option("--limit", type=int, default=None, help="Only the first N kept samples.")
@click.option("--overwrite", is_flag=True,
              help="Write into a non-empty --to (files of the same names are replaced, others "
                   "stay); without it a non-empty --to is refused.")
@click.option("--scale-from", type=click.Path(exists=True, file_okay=False), default=None,
              help="The train split's build: its scale factor goes into "
                   "TO/sdfprep_scale_factor.json (a test split is normalised with its train "
                   "split's factor). Default: this build's own.")
@click.option("--mano-root", type=click.Path(exists=True), default=None,
              help="gsdf: the MANO model folder (MANO_RIGHT.pkl): DexYCB's hand_trans "
                   "(wrist - J_0(betas); without it three nulls) and the hands of the "
                   "evaluation meshes of a test split.")
@click.option("--dexycb-root", type=click.Path(exists=True, file_okay=False), default=None,
              help="DexYCB: the DexYCB folder. gsdf: the export then holds its original "
                   "640 x 480 images with their camera and boxes, as gSDF's cocoify_dexycb "
                   "writes them (default: sdfprep's 256 x 256 crop with the crop's camera), "
                   "and the objects of a test split's evaluation meshes (data/mesh_data/). "
                   "Every format: the YCB models, for a build made before the object boxes "
                   "were stored.")
@click.option("--shapenet-root", type=click.Path(exists=True, file_okay=False), default=None,
              help="ObMan: ShapeNetCore.v2. gsdf: the objects of a test split's evaluation "
                   "meshes (data/test/mesh_obj/). Every format: the models, for a build made "
                   "before the object boxes were stored.")
@click.option("--split-tag", default=None,
              help="gsdf: the name after the stage in splits/<stage>_<tag>.json (gSDF's "
                   "trainset_3d_split / testset_split): not all digits, no '_'. Default: the "
                   "published name (87k, 6k, 29k, 5k) for a whole build of a published "
                   "--ids list, else sdfprep<N>.")
@click.option("--no-eval-meshes", is_flag=True,
              help="gsdf, a test split: do not write the ground-truth meshes gSDF's "
                   "evaluation opens (mesh_hand/, mesh_obj/; they need --mano-root and "
                   "--shapenet-root or --dexycb-root).")
def export_cmd(out_dir, fmt, to_dir, no_images, limit, overwrite, scale_from,
               mano_root, dexycb_root, shapenet_root, split_tag, no_eval_meshes) -> None:
    """Write a build in the layout existing AlignSDF / gSDF training code reads."""
    from sdfprep.export import export

    kw = {"limit": limit, "overwrite": overwrite, "scale_from": scale_from}
    if fmt in ("alignsdf", "gsdf"):
        kw["images"] = not no_images
    for flag, value in (("--mano-root", mano_root), ("--split-tag", split_tag),
                        ("--no-eval-meshes", no_eval_meshes or None)):
        if value is not None and fmt != "gsdf":
            raise click.UsageError(f"{flag} is used by --format gsdf only")
    if mano_root is not None:
        kw["mano_root"] = mano_root
    if split_tag is not None:
        kw["split_tag"] = split_tag
    if no_eval_meshes:
        kw["eval_meshes"] = False
    if dexycb_root is not None:
        kw["dexycb_root"] = dexycb_root
    if shapenet_root is not None:
        kw["shapenet_root"] = shapenet_root
    r = export(out_dir, to_dir, format=fmt, **kw)
    click.echo(f"exported {r['samples']} samples ({r['dataset']} {r['split']}) to {r['to_dir']}")
    if r.get("scale_factor"):
        click.echo(f"  scale factor {r['scale_factor']:.6f} (sdfprep_scale_factor.json)")
    if r.get("gsdf_split"):
        click.echo(f"  gSDF split {r['gsdf_split']!r} (trainset_3d_split / testset_split), "
                   f"annotation {r['annotation']}")


@cli.group()
def mano() -> None:
    """MANO model files (never shipped with sdfprep: download them from the MANO site)."""


@mano.command("convert")
@click.argument("src", type=click.Path(exists=True))
@click.argument("dst", type=click.Path(dir_okay=False))
@click.option("--side", type=click.Choice(["right", "left"]), default=None,
              help="Which hand SRC holds (default: from the file).")
def mano_convert(src: str, dst: str, side: str | None) -> None:
    """Convert a MANO .pkl (chumpy format or cleaned) into a plain .npz, once."""
    from sdfprep.mano import convert_mano

    out = convert_mano(src, dst, side=side)
    click.echo(f"wrote {out}")


cli.add_command(evaluate_cmd)
cli.add_command(reconstruct_cmd)
cli.add_command(show_cmd)
cli.add_command(train_cmd)


def main(argv: list[str] | None = None) -> int:
    """Entry point: runs the click group inside the one error boundary."""
    try:
        cli.main(args=argv, prog_name="sdfprep", standalone_mode=False)
    except SdfprepError as exc:
        click.echo(f"error: {exc}", err=True)
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        return 130
    except click.ClickException as exc:
        exc.show()
        return exc.exit_code
    return 0


if __name__ == "__main__":
    sys.exit(main())
