"""``sdfprep show``: sample cards of a build (thin: the library is :mod:`sdfprep.pictures`;
errors reach :func:`sdfprep.cli.main.main`'s boundary)."""

from __future__ import annotations

import click


@click.command("show")
@click.argument("build_dir", type=click.Path(exists=True, file_okay=False))
@click.argument("sample_id", required=False)
@click.option("--out", "out", required=True, type=click.Path(),
              help="The PNG written (one sample), or the folder of the cards (--all).")
@click.option("--all", "all_samples", is_flag=True,
              help="Cards of the build's kept samples in manifest order, one <id>.png each "
                   "in --out.")
@click.option("--limit", type=click.IntRange(0), default=None,
              help="With --all: at most N cards (default: every sample).")
@click.option("--rejected", is_flag=True,
              help="With --all: cards of the rejected samples instead (<id>_rejected.png), "
                   "drawn from the input tree recorded in build.json: the reason, the image "
                   "and the hand and object mesh vertices.")
def show_cmd(build_dir, sample_id, out, all_samples, limit, rejected) -> None:
    """Picture of one sample (or --all): image and joints, inside points, SDF slices, filters.

    A kept sample is drawn from the build alone; a rejected one from the dataset's files
    (their paths are in BUILD_DIR/build.json). Panels: docs/pictures.md.
    """
    from sdfprep.pictures import card, write_cards

    if all_samples == bool(sample_id):
        raise click.UsageError("give a SAMPLE_ID or --all (not both)")
    if not all_samples and (rejected or limit is not None):
        raise click.UsageError("--rejected and --limit go with --all (a SAMPLE_ID is drawn "
                               "as what its manifest entry says: kept or not)")
    if all_samples:
        pictures = write_cards(build_dir, out, limit=limit, rejected=rejected)
        what = "rejected" if rejected else "kept"
        click.echo(f"wrote {len(pictures)} card(s) of {what} samples to {out}")
        return
    picture = card(build_dir, sample_id, out)
    click.echo(f"wrote {picture.path} ({picture.width} x {picture.height})")
