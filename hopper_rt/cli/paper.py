"""``hopper-rt paper``: regenerate Figs. 3-7 of the paper's Section 3."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import click

from hopper_rt.atomic import atomic_output
from hopper_rt.cli.config_cmd import config_option
from hopper_rt.cli.paths import check_writable
from hopper_rt.config import load_config
from hopper_rt.errors import HopperError

FIGURES = (3, 4, 5, 6, 7)


def _run_study(number: int, cfg, seed: int, hops: int, progress) -> dict:
    from hopper_rt.section3 import studies

    if number == 3:
        return studies.fig3(cfg, progress)
    if number == 6:
        return studies.fig6(cfg, hops, progress)
    return getattr(studies, f"fig{number}")(cfg, seed, hops, progress)


def _summarise(data: dict, cfg) -> dict:
    """Mean and max relative height error, and re-convergence after ground changes."""
    from hopper_rt.section3 import studies

    if data["figure"] == 3:
        errors = studies.fig3_errors(data)
        return {"mean_rel_error": _mean(errors), "max_rel_error": max(errors),
                "errors_over": "all return-map points: |Eq. 6 - model (a)| / model (a)"}
    errors = studies.relative_errors(data["hops"], cfg.error_from_hop)
    summary = {"mean_rel_error": _mean(errors), "max_rel_error": max(errors, default=0.0),
               "errors_over": f"hops {cfg.error_from_hop}..{data['hops'][-1]['n']}"}
    if data["model"] == "compliant":
        p = data["params"]
        summary["reconverge_hops"] = {
            "to_soft": studies.reconvergence(data["hops"], p["soft_after_hop"],
                                             cfg.reconverge_tolerance),
            "to_hard": studies.reconvergence(data["hops"], p["hard_after_hop"],
                                             cfg.reconverge_tolerance),
        }
    return summary


def _mean(values: list[float]) -> float:
    return sum(values) / len(values) if values else 0.0


def _table(summaries: dict[int, dict], tolerance: float) -> str:
    lines = [
        f"{'figure':<7}{'mean err':>10}{'max err':>10}  hops outside {tolerance:.0%} "
        "after a ground change (to soft, to hard)",
    ]
    for number, s in summaries.items():
        recon = s.get("reconverge_hops")
        text = "-" if recon is None else ", ".join(
            "not back" if v is None else str(v) for v in recon.values())
        lines.append(f"{number:<7}{s['mean_rel_error']:>10.2%}{s['max_rel_error']:>10.2%}  {text}")
    return "\n".join(lines)


def _write_json(path: Path, data) -> None:
    with atomic_output(path) as fh:  # never through a planted symlink
        fh.write(json.dumps(data, indent=1).encode())


@click.command(short_help="Regenerate Figs. 3-7 of Section 3 as PNG and JSON.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path),
              default=Path("paper-out"), show_default=True,
              help="Folder for figN.png, figN.json and summary.json.")
@click.option("--figure", "figures", type=click.Choice([str(f) for f in FIGURES]),
              multiple=True, help="A figure to make; repeat for several. Default: all.")
@click.option("--seed", type=click.IntRange(min=0), default=None,
              help="Seed of the random demands (Figs. 4, 5, 7). Default: paper.seed.")
@click.option("--hops", type=click.IntRange(4, 100000), default=None,
              help="Hops per run of Figs. 4-7. Default: paper.hops.")
@config_option
def paper(out_dir: Path, figures: tuple[str, ...], seed: int | None, hops: int | None,
          config_path: Path | None) -> None:
    """Regenerate Figs. 3-7 of the paper (Section 3) as PNG plots and JSON.

    Prints a summary: per figure, the mean and max relative height error |h - h_d| / h_d
    (from hop paper.error_from_hop on; for Fig. 3, Eq. 6 against model (a)) and, for the
    compliant-ground Figs. 6-7, how many hops after each ground change stayed outside the
    re-convergence tolerance.
    """
    from hopper_rt.section3.figures import plot_figure

    cfg = load_config(config_path).paper
    seed = cfg.seed if seed is None else seed
    hops = cfg.hops if hops is None else hops
    chosen = sorted({int(f) for f in figures}) or list(FIGURES)
    check_writable(out_dir / "summary.json", "--out")  # made, and tried, before the work
    total = sum(len(cfg.fig3.q_m_s) if f == 3 else hops for f in chosen)
    started = time.perf_counter()
    summaries: dict[int, dict] = {}
    with click.progressbar(length=total, label="Section 3 studies", file=sys.stderr,
                           show_pos=True) as bar:
        for number in chosen:
            try:
                data = _run_study(number, cfg, seed, hops, bar.update)
            except HopperError as err:  # say which figure's study could not be made
                raise type(err)(f"Fig. {number}: {err}") from err
            _write_json(out_dir / f"fig{number}.json", data)
            plot_figure(data, out_dir / f"fig{number}.png")
            summaries[number] = _summarise(data, cfg)
            if not sys.stderr.isatty():  # (the bar draws on a terminal only)
                click.echo(f"paper: Fig. {number} written "
                           f"({time.perf_counter() - started:.1f} s)", err=True)
    elapsed = time.perf_counter() - started
    summary = {"seed": seed, "hops": hops, "elapsed_s": elapsed,
               "figures": {str(k): v for k, v in summaries.items()}}
    _write_json(out_dir / "summary.json", summary)
    click.echo(_table(summaries, cfg.reconverge_tolerance))
    click.echo(f"seed {seed}, {hops} hops; wrote {out_dir}/ in {elapsed:.1f} s")
