"""The ``forcetrack`` command: thin wrappers that parse, call one library function, and print.

A user mistake prints one line on stderr and exits with code 2; never a traceback.
"""

from __future__ import annotations

import json
import os
import sys
from pathlib import Path
from typing import Any, Sequence

import click

from .errors import ForcetrackError

DEFAULT_OUT = Path("out")


def _overrides(items: Sequence[str]) -> dict[str, Any]:
    from .scenario import parse_override

    return dict(parse_override(s) for s in items)


def _load(path: str | None, sets: Sequence[str]):
    from . import default_scenario
    from .scenario import load_scenario

    if path is None:
        return default_scenario().with_overrides(_overrides(sets))
    return load_scenario(path, _overrides(sets))


def _write_json(path: str | None, data: Any) -> None:
    if path:
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(data, indent=2) + "\n", encoding="utf-8")
        click.echo(f"wrote {p}", err=True)


def _print_metrics(name: str, metrics: dict[str, Any]) -> None:
    click.echo(f"{name}:")
    units = {"force_error_rms": "N", "force_error_max": "N", "force_overshoot": "N", "settling_time": "s",
             "contact_loss_fraction": "", "stiffness_estimate": "N/m", "first_contact_time": "s",
             "real_time_factor": "", "wall_time": "s"}
    for key, value in metrics.items():
        txt = "null" if value is None else f"{value:.6g}"
        click.echo(f"  {key:<22} {txt} {units.get(key, '')}".rstrip())


class _Progress:
    """Progress on stderr for anything that takes more than a few seconds."""

    def __init__(self, label: str) -> None:
        self.label, self._last = label, -1

    def __call__(self, fraction: float, message: str = "") -> None:
        pct = int(100 * fraction)
        if pct == self._last:
            return
        self._last = pct
        line = f"{self.label} [{pct:3d}%] {message}"
        if sys.stderr.isatty():
            click.echo("\r" + line.ljust(79), err=True, nl=pct >= 100)
        elif pct % 25 == 0 or pct >= 100:
            click.echo(line, err=True)


_set_option = click.option("--set", "sets", multiple=True, metavar="SECTION.KEY=VALUE",
                           help="Override a scenario key (repeatable), e.g. --set controller.law=admittance.")
_json_option = click.option("--json", "json_path", type=click.Path(dir_okay=False),
                            help="Write the results as JSON to this file.")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="forcetrack")
def cli() -> None:
    """Contact-force control for robotic polishing: simulate, analyse, reproduce the paper."""


@cli.command()
@click.argument("scenario", required=False, type=click.Path(dir_okay=False))
@click.option("--workpiece", type=click.Choice(["curved", "complex"]), default=None,
              help="The part: without SCENARIO, the paper's curved (default) or complex experiment.")
@_set_option
@_json_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=str(DEFAULT_OUT / "run"),
              show_default=True, help="Folder for the figure and the run log.")
@click.option("--view", is_flag=True, help="Open MuJoCo's viewer (where a display exists).")
@click.option("--render", "render_path", type=click.Path(dir_okay=False),
              help="Draw the arm at the part half way along the path (PNG, offscreen).")
def run(scenario: str | None, workpiece: str | None, sets: Sequence[str], json_path: str | None,
        out_dir: str, view: bool, render_path: str | None) -> None:
    """The main job: the paper's polishing experiment on the UR5e in MuJoCo (embedded default:
    the curved aluminium part; --workpiece complex: the nickel freeform), or SCENARIO. Prints the
    metrics, writes the position and force figure and the run log (MCAP, written as the run goes,
    and its CSV export) into --out."""
    from . import default_scenario
    from .scenario import load_scenario

    overrides = _overrides(sets)
    if scenario is None:
        sc = default_scenario(f"paper-ur5e-{workpiece or 'curved'}.toml").with_overrides(overrides)
    else:
        if workpiece:
            overrides = {"workpiece.kind": workpiece, **overrides}
        sc = load_scenario(scenario, overrides)
    if render_path and not render_path.lower().endswith(".png"):
        raise ForcetrackError(f"--render {render_path!r}: must be a .png file")
    if render_path and not view:
        os.environ.setdefault("MUJOCO_GL", "osmesa")  # read when mujoco's renderer first loads
    out = Path(out_dir)
    if sc.robot.plant == "axis":
        if view or render_path:
            raise ForcetrackError("--view and --render need an arm plant (robot.plant = 'ur5e' or 'mjcf')")
        _simulate_and_report(sc, out / f"{sc.name}.png", out / f"{sc.name}.csv", json_path)
        return
    from .arm_run import simulate_arm
    from .log import mcap_to_csv
    from .plot_log import plot_arm_run

    out.mkdir(parents=True, exist_ok=True)
    log = out / f"{sc.name}.mcap"
    res = simulate_arm(sc, trace=True, log=log, progress=_Progress(sc.name), render=render_path, view=view)
    _print_metrics(sc.name, res.metrics)
    fig = plot_arm_run(res.trace, out / f"{sc.name}.png", title=sc.name)
    csv = mcap_to_csv(log, out / f"{sc.name}.csv")
    for p in (fig, log, csv) + ((Path(render_path),) if render_path else ()):
        click.echo(f"wrote {p}", err=True)
    _write_json(json_path, res.to_dict())


@cli.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@_set_option
@_json_option
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), help="Write a figure (PNG).")
@click.option("--log", "log_path", type=click.Path(dir_okay=False), help="Write the time series (CSV) as it runs.")
def simulate(scenario: str, sets: Sequence[str], json_path: str | None, plot_path: str | None,
             log_path: str | None) -> None:
    """Simulate SCENARIO and print its metrics."""
    if plot_path and not plot_path.lower().endswith(".png"):
        raise ForcetrackError(f"--plot {plot_path!r}: must be a .png file")
    _simulate_and_report(_load(scenario, sets), plot_path, log_path, json_path)


def _simulate_and_report(sc: Any, plot_path: str | Path | None, log_path: str | Path | None,
                         json_path: str | None) -> None:
    """Simulate, print the metrics, write the figure, the log (as the run goes) and the JSON."""
    from .run import simulate as _simulate

    if log_path is not None:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    res = _simulate(sc, trace=plot_path is not None, log=log_path)
    _print_metrics(sc.name, res.metrics)
    if plot_path:
        from .plots import plot_run

        click.echo(f"wrote {plot_run(res.trace, plot_path, title=sc.name, F_d=sc.controller.F_d)}", err=True)
    if log_path:
        click.echo(f"wrote {log_path}", err=True)
    _write_json(json_path, res.to_dict())


@cli.command()
@click.argument("scenario", type=click.Path(dir_okay=False))
@_set_option
@_json_option
def stability(scenario: str, sets: Sequence[str], json_path: str | None) -> None:
    """Stability of SCENARIO's loop: Sect. 3.3 as written, and the sampled loop that really runs."""
    from .analysis.stability import stability_report

    sc = _load(scenario, sets)
    report = stability_report(sc)
    click.echo(f"{sc.name}:")
    for key, value in report.items():
        click.echo(f"  {key:<36} {_short(value)}")
    _write_json(json_path, {"name": sc.name, **report, "scenario": sc.to_dict()})


def _short(v: Any) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, list):
        return "[" + ", ".join(_short(x) for x in v) + "]"
    return "null" if v is None else str(v)


@cli.command()
@click.argument("study", type=click.Choice(["section4", "section5", "section6"]))
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=None,
              help="Folder for figures and tables [default: out/STUDY].")
@click.option("--reproduction", "reproduction_path", type=click.Path(dir_okay=False),
              default="REPRODUCTION.md", show_default=True,
              help="The REPRODUCTION.md whose block for this study is regenerated.")
def reproduce(study: str, out_dir: str | None, reproduction_path: str) -> None:
    """Reproduce a study of the paper: figures, a metrics table, and its block of REPRODUCTION.md."""
    import importlib

    module = "bench" if study == "section6" else study
    fn = getattr(importlib.import_module(f".experiments.{module}", __package__), f"reproduce_{study}")
    out = Path(out_dir) if out_dir else DEFAULT_OUT / study
    result = fn(out, reproduction_path=reproduction_path, progress=_Progress(study))
    click.echo(str(result))


@cli.command()
@click.option("--plant", type=click.Choice(["axis", "ur5e"]), default="axis", show_default=True)
@click.option("--quick", is_flag=True, help="Short runs (what CI runs; under two minutes on the axis).")
@_json_option
@click.option("--out", "md_path", type=click.Path(dir_okay=False), default=None,
              help="The Markdown report to regenerate [default: BENCHMARKS.md; BENCHMARKS-ur5e.md for the arm].")
@click.option("--tune", is_flag=True, help="Re-tune every law on the plant's tuning set first (writes "
              "data/tuned.toml; data/tuned-ur5e.toml for the arm).")
def bench(plant: str, quick: bool, json_path: str | None, md_path: str | None, tune: bool) -> None:
    """Every law on the benchmark catalog, in the same runs: metrics, Table 2, BENCHMARKS.md."""
    from importlib import resources

    from .experiments import bench as B

    if tune:
        tuned = B.tune(progress=_Progress("tune"), plant=plant)
        with resources.as_file(resources.files("forcetrack") / "data" / B.TUNED_FILES[plant]) as p:
            click.echo(f"wrote {B.write_tuned(tuned, p, plant)}", err=True)
    res = B.run_bench(plant, quick=quick, progress=_Progress("bench"))
    md_path = md_path or ("BENCHMARKS.md" if plant == "axis" else f"BENCHMARKS-{plant}.md")
    cmd = "forcetrack bench" + (f" --plant {plant}" if plant != "axis" else "") + (" --quick" if quick else "")
    click.echo(f"wrote {B.write_benchmarks_md(res, md_path, cmd)}", err=True)
    for line in B.claims(res):
        click.echo(line)
    click.echo(str(res))
    _write_json(json_path, res.to_dict())


@cli.command()
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("--out", "out_png", type=click.Path(dir_okay=False), default=None,
              help="The PNG to write [default: LOG with .png].")
def plot(log: str, out_png: str | None) -> None:
    """Redraw a run's figure from its log (MCAP or CSV)."""
    from .plot_log import plot_log

    if not Path(log).is_file():
        raise ForcetrackError(f"plot error: {log!r}: no such file")
    click.echo(f"wrote {plot_log(log, out_png or Path(log).with_suffix('.png'), title=Path(log).stem)}", err=True)


@cli.command()
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the table as JSON.")
def uncertainty(json_path: str | None) -> None:
    """The uncertainty analysis of Eqs. 39-41: Table 1 rebuilt from the paper's sensor specifications."""
    from .analysis.uncertainty import format_table1_markdown, table1

    rows = table1()
    click.echo(format_table1_markdown(rows))
    _write_json(json_path, rows)


@cli.command()
@click.option("--markdown", is_flag=True, help="As a Markdown table (the README's).")
def schema(markdown: bool) -> None:
    """Print every scenario key with its default, unit and allowed values."""
    from .scenario import schema_rows

    if markdown:
        click.echo("| key | default | unit | allowed | meaning |\n|---|---|---|---|---|")
    for key, default, unit, allowed, doc in schema_rows():
        if markdown:
            click.echo(f"| `{key}` | {default} | {unit} | {allowed} | {doc} |")
        else:
            click.echo(f"{key:<30} {default:<14} {unit:<9} {allowed:<40} {doc}")


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point: runs the CLI, turning user errors into one line on stderr and exit code 2."""
    try:
        cli.main(args=list(argv) if argv is not None else None, prog_name="forcetrack",
                 standalone_mode=False)
    except ForcetrackError as exc:
        click.echo(f"forcetrack: {exc}", err=True)
        return 2
    except click.ClickException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError" and exc.ctx is not None:  # bare `forcetrack`
            click.echo(exc.ctx.get_help())
            return 0
        click.echo(f"forcetrack: {exc.format_message()}", err=True)
        return exc.exit_code
    except click.exceptions.Abort:
        click.echo("forcetrack: aborted", err=True)
        return 130
    except OSError as exc:
        click.echo(f"forcetrack: {exc.filename or ''}: {exc.strerror or exc}", err=True)
        return 2
    return 0


def _entry() -> None:  # pragma: no cover
    sys.exit(main())


if __name__ == "__main__":  # pragma: no cover
    _entry()
