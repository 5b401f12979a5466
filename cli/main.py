"""``sdfprep`` command-line front end.

Thin by design: parse options, set up logging and progress, call the library, and turn
:class:`sdfprep.SdfprepError` into a one-line message and an exit code (one error boundary,
in :func:`main`). Everything else lives in the ``sdfprep`` package.
"""

from __future__ import annotations

import json
import logging
import sys

import click

import sdfprep
from sdfprep.errors import SdfprepError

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
              show_default=True, help="Output folder for demo.h5 and summary.json.")
@click.option("--seed", type=int, default=0, show_default=True,
              help="Seed of the hand pose and the point sampling.")
@click.option("--threads", type=int, default=0, show_default=True,
              help="Threads for native queries (0 = all cores).")
def demo(out_dir: str, seed: int, threads: int) -> None:
    """Run the engine on an embedded hand-object pair (no dataset or MANO file needed)."""
    from sdfprep.demo import run_demo

    summary = run_demo(out_dir, seed=seed, threads=threads)
    sec = summary["seconds"]
    c = summary["contact"]
    click.echo(f"sdfprep {summary['sdfprep_version']} demo: {summary['points']:,} signed points "
               f"({summary['points_per_mesh']:,} per mesh) -> {summary['output']} "
               f"({summary['bytes'] / 1e6:.2f} MB)")
    click.echo(f"  sign methods: hand {summary['sign_method']['hand']}, "
               f"object {summary['sign_method']['object']}")
    click.echo(f"  double-sided: hand {summary['double_sided']['hand']}")
    click.echo(f"                object {summary['double_sided']['object']}")
    click.echo(f"  contact: mesh distance {c['mesh_distance'] * 1e3:.2f} mm, vertex distance "
               f"{c['vertex_distance'] * 1e3:.2f} mm, penetration {c['penetration_depth'] * 1e3:.2f}"
               f" mm -> {'in contact' if summary['in_contact'] else 'NOT in contact'} (5 mm)")
    for mesh in ("hand", "obj"):
        s = summary[f"sdf_{mesh}_mm"]
        click.echo(f"  sdf_{mesh}: {s['min']:.1f} .. {s['max']:.1f} mm, median {s['median']:.1f}"
                   f" mm, inside {100 * s['inside_fraction']:.1f}%")
    click.echo(f"  seconds: double-sided {sec['double_sided']:.2f}, contact {sec['contact']:.2f}, "
               f"sampling {sec['sampling']:.2f}")


@cli.command("inspect-mesh")
@click.argument("mesh_file", type=click.Path(exists=True, dir_okay=False))
@click.option("--no-double-sided", is_flag=True, help="Skip the double-sided test.")
@click.option("--json", "as_json", is_flag=True, help="Print JSON instead of text.")
def inspect_mesh(mesh_file: str, no_double_sided: bool, as_json: bool) -> None:
    """Topology, sign method and double-sided verdict of one mesh file (OBJ, PLY, ...)."""
    from sdfprep.io_mesh import load_mesh_file

    v, f = load_mesh_file(mesh_file)
    topo = sdfprep.mesh_topology(v, f)
    report = {"file": mesh_file, "vertices": int(len(v)), "faces": int(len(f)),
              "closed": topo.is_closed, "components": topo.components,
              "boundary_edges": topo.boundary_edges,
              "nonmanifold_edges": topo.nonmanifold_edges,
              "misoriented_edges": topo.misoriented_edges,
              "coplanar_part_faces": topo.coplanar_part_faces,
              "volume": topo.volume, "sign_method": sdfprep.choose_sign_method(topo)}
    if not no_double_sided:
        r = sdfprep.double_sided_test(v, f, name=mesh_file)
        report.update(double_sided_rejected=r.rejected, wrong_obs_ratio=r.wrong_obs_ratio,
                      bad_tri_ratio=r.bad_tri_ratio)
    if as_json:
        click.echo(json.dumps(report, indent=2))
    else:
        for k, val in report.items():
            click.echo(f"{k:>20}: {val}")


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
