"""The ``forcetrack`` command: thin wrappers that parse, call one library function, and print.

A user mistake prints one line on stderr and exits with code 2; never a traceback.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any, Sequence

import click

from .errors import ForcetrackError, SafetyStop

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


def _write_json(path: str | None, command: str, body: dict[str, Any]) -> None:
    """Write the command's JSON document (``documents.document``: docs/json.md)."""
    if path:
        from .documents import document

        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps(document(command, body), indent=2) + "\n", encoding="utf-8")
        click.echo(f"wrote {p}", err=True)


#: the unit printed after each metric (docs/json.md lists them all)
METRIC_UNITS = {"force_error_rms": "N", "force_error_max": "N", "force_overshoot": "N", "settling_time": "s",
                "contact_loss_fraction": "", "stiffness_estimate": "N/m", "first_contact_time": "s",
                "force_true_max": "N", "normal_error_max": "deg", "real_time_factor": "", "wall_time": "s", "period_jitter_p99": "s",
                "overruns": "", "overrun_fraction": "", "compute_p99": "s", "packets_lost": "", "latency_p99": "s"}


def _print_metrics(name: str, metrics: dict[str, Any], wall_time: float | None = None) -> None:
    click.echo(f"{name}:")
    rows = dict(metrics) if wall_time is None else {**metrics, "wall_time": wall_time}
    for key, value in rows.items():
        txt = "null" if value is None else f"{value:.6g}"
        click.echo(f"  {key:<22} {txt} {METRIC_UNITS.get(key, '')}".rstrip())


def _progress(label: str) -> Any:
    from .progress import Progress

    return Progress(label)


def _complete_scenario(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[Any]:
    """Shell completion of SCENARIO: the built-in names, then TOML files."""
    from click.shell_completion import CompletionItem

    from .scenario import builtin_scenarios

    items = [CompletionItem(n) for n in builtin_scenarios() if n.startswith(incomplete)]
    return items + [CompletionItem(incomplete, type="file")]


def _complete_set(ctx: click.Context, param: click.Parameter, incomplete: str) -> list[Any]:
    """Shell completion of --set: every scenario key, as ``section.key=``."""
    from click.shell_completion import CompletionItem

    from .scenario import schema_rows

    return [CompletionItem(f"{key}=", help=doc) for key, _d, _u, _a, doc in schema_rows()
            if key.startswith(incomplete)]


_set_option = click.option("--set", "sets", multiple=True, metavar="SECTION.KEY=VALUE",
                           shell_complete=_complete_set, help="Override a scenario key (repeatable), e.g. --set controller.law=admittance.")
_json_option = click.option("--json", "json_path", type=click.Path(dir_okay=False),
                            help="Write the results as JSON to this file.")


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="forcetrack")
def cli() -> None:
    """Contact-force control for robotic polishing: simulate, analyse, reproduce the paper."""


@cli.command()
@click.argument("scenario", required=False, shell_complete=_complete_scenario)
@click.option("--workpiece", type=click.Choice(["curved", "complex"]), default=None,
              help="The part: without SCENARIO, the paper's curved (default) or complex experiment.")
@_set_option
@_json_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=str(DEFAULT_OUT / "run"),
              show_default=True, help="Folder for the figure and the run log.")
@click.option("--view", is_flag=True, help="Open MuJoCo's viewer (where a display exists).")
@click.option("--render", "render_path", type=click.Path(dir_okay=False),
              help="Draw the arm at the part half way along the path (PNG, offscreen: EGL or OSMesa).")
@click.option("--robot", "robot_url", default=None, metavar="URL",
              help="Drive a robot instead of the in-process arm: udp://HOST:PORT (forcetrack serve), "
                   "ur://HOST (a UR through ur_rtde), replay://LOG.mcap (a logged run).")
@click.option("--realtime", is_flag=True, help="Run the in-process arm on the wall clock, each period held "
              "to run.Ts (default: as fast as possible).")
@click.option("--live", "live_port", type=click.IntRange(0, 65535), is_flag=False, flag_value=8765, default=None,
              metavar="[PORT]", help="Serve the run live to Foxglove on ws://127.0.0.1:PORT (default 8765; 0: any "
              "free port) while it goes; real-time runs (--realtime, udp://, ur://) do on 8765 unless --no-live "
              "(docs/live.md).")
@click.option("--no-live", "no_live", is_flag=True, help="Do not serve a real-time run live.")
def run(scenario: str | None, workpiece: str | None, sets: Sequence[str], json_path: str | None,
        out_dir: str, view: bool, render_path: str | None, robot_url: str | None, realtime: bool,
        live_port: int | None, no_live: bool) -> None:
    """The main job: the paper's polishing experiment on the UR5e in MuJoCo (embedded default:
    the curved aluminium part; --workpiece complex: the nickel freeform), or SCENARIO (a TOML file
    or a built-in name). Prints the metrics, writes the position and force figure and the run log
    (MCAP, written as the run goes, and its CSV export) into --out."""
    from .scenario import load_builtin_scenario, load_scenario

    overrides = _overrides(sets)
    replay = robot_url[len("replay://"):] if robot_url and robot_url.startswith("replay://") else None
    if scenario is None and replay is not None and workpiece is None:  # the scenario it was recorded with
        from .runtime.replay import logged_scenario

        sc = logged_scenario(replay).with_overrides(overrides)
    elif scenario is None:
        sc = load_builtin_scenario(f"paper-ur5e-{workpiece or 'curved'}", overrides)
    else:
        if workpiece:
            overrides = {"workpiece.kind": workpiece, **overrides}
        sc = load_scenario(scenario, overrides)
    if render_path and not render_path.lower().endswith(".png"):
        raise ForcetrackError(f"--render {render_path!r}: must be a .png file")
    out = Path(out_dir)
    if sc.robot.plant == "axis":
        if view or render_path or live_port is not None:
            raise ForcetrackError("--view, --render and --live need an arm plant (robot.plant = 'ur5e' or 'mjcf')")
        _simulate_and_report(sc, out / f"{sc.name}.png", out / f"{sc.name}.mcap", json_path, "run")
        return
    if render_path and not view:
        from .render import use_offscreen_backend

        use_offscreen_backend()  # sets MUJOCO_GL before mujoco loads, or refuses in one line
    from .arm_run import simulate_arm

    backend = None
    if robot_url is not None:
        if render_path or view:
            raise ForcetrackError("--render and --view draw the in-process arm: not with --robot")
        from .backends import open_robot

        backend = open_robot(robot_url, sc)
    out.mkdir(parents=True, exist_ok=True)
    log = out / f"{sc.name}.mcap"
    if replay is not None:
        backend.check_period(sc.run.Ts)
        if log.resolve() == Path(replay).resolve():
            raise ForcetrackError(f"--robot {robot_url!r}: the run's log {log} would overwrite the replayed "
                                  "file; give another --out")
    live = _start_live(live_port, no_live, realtime or (robot_url or "").startswith(("udp://", "ur://")))
    try:
        with _progress(sc.name) as progress:
            res = simulate_arm(sc, trace=True, log=log, progress=progress, render=render_path, view=view,
                               backend=backend, clock="wall" if realtime else "sim", live=live)
    except SafetyStop as exc:  # the robot is held; report what was measured, then exit 3
        if exc.partial is not None:
            _report_arm(sc, exc.partial, out, log, json_path)
        raise
    finally:
        if live is not None:
            live.close()
    _report_arm(sc, res, out, log, json_path)
    if render_path:
        click.echo(f"wrote {render_path}", err=True)


@cli.command()
@click.argument("scenario", required=False, shell_complete=_complete_scenario)
@_set_option
@click.option("--host", default="127.0.0.1", show_default=True, help="Address to listen on (loopback by default).")
@click.option("--port", default=0, show_default=True, type=click.IntRange(0, 65535),
              help="UDP port (0: any free port; the first line printed says which).")
@click.option("--allow", "allow", multiple=True, metavar="ADDRESS",
              help="A client address allowed to command the arm (repeatable) [default: the loopback addresses].")
@click.option("--duration", default=0.0, show_default=True, type=click.FloatRange(min=0.0),
              help="Stop serving after this many seconds (0: until Ctrl-C or SIGTERM).")
@click.option("--keep/--restart", "keep", default=False, show_default=True,
              help="--restart: each new client gets the arm restarted at its start, its clock at 0 (a run over "
                   "the link then starts as an in-process run); --keep: the arm stays as the last client left it.")
def serve(scenario: str | None, sets: Sequence[str], host: str, port: int, allow: Sequence[str],
          duration: float, keep: bool) -> None:
    """Run the simulated arm of SCENARIO (default: the curved part) as a robot's servo controller,
    in real time, over UDP: the paper's architecture. Prints `listening on udp://HOST:PORT` first;
    drive it with `forcetrack run SCENARIO --robot udp://HOST:PORT`. Without a valid command for
    robot.watchdog_periods periods, it holds the arm still."""
    import signal as os_signal

    from .arm_run import make_backend
    from .backends.udp_server import UdpServer
    from .scenario import load_builtin_scenario, load_scenario

    sc = load_builtin_scenario("paper-ur5e-curved", _overrides(sets)) if scenario is None else \
        load_scenario(scenario, _overrides(sets))
    if sc.robot.plant == "axis":
        raise ForcetrackError("serve: robot.plant = 'axis': serve runs an arm ('ur5e' or 'mjcf')")
    from .runtime.build import with_faults

    backend = with_faults(sc, make_backend(sc))  # the robot's side of [faults], if any
    server = UdpServer(backend, host=host, port=port, allow=tuple(allow) or ("127.0.0.0/8",),
                       watchdog_periods=sc.robot.watchdog_periods, restart_per_client=not keep)
    from .realtime import set_fifo

    fifo = set_fifo()  # the servo controller's own 500 Hz tick, where the process may have it
    h, p = server.address
    click.echo(f"listening on udp://{h}:{p}")
    click.echo(f"serve: {fifo}", err=True)
    sys.stdout.flush()
    os_signal.signal(os_signal.SIGTERM, _interrupt)
    try:
        server.run(duration=duration or None)
    except KeyboardInterrupt:
        pass
    finally:
        server.close()
    st = server.stats()
    click.echo("served: " + ", ".join(f"{k} {v}" for k, v in st.items() if not isinstance(v, dict)), err=True)


def _start_live(port: int | None, no_live: bool, realtime: bool) -> Any:
    """The live view of a run (docs/live.md), started; None if not asked for. Asked for (--live
    PORT), a port it cannot serve on is a one-line error before anything moves; a real-time run's
    default server on 8765 that cannot start is said in one line, and the run goes on without it."""
    if no_live:
        if port is not None:
            raise ForcetrackError("--live and --no-live: give one")
        return None
    if port is None and not realtime:
        return None
    from .io.results import ARM_COLUMNS, ARM_UNITS
    from .view.live import DEFAULT_PORT, LiveView

    try:
        live = LiveView(ARM_COLUMNS, ARM_UNITS, port=DEFAULT_PORT if port is None else port).start()
    except ForcetrackError as exc:
        if port is not None:
            raise
        click.echo(f"live: not served ({exc}); the run goes on without it", err=True)
        return None
    live.on_first_row = lambda v: click.echo(f"live: {v.url} (Foxglove: Open connection -> Foxglove WebSocket)",
                                             err=True)
    return live


def _report_arm(sc: Any, res: Any, out: Path, log: Path, json_path: str | None) -> None:
    from .log import mcap_to_csv
    from .plot_log import plot_arm_run

    _print_metrics(sc.name, res.metrics, res.wall_time)
    if res.realtime is not None:
        click.echo(f"real time: {res.realtime}", err=True)
    est = (res.estimate or {}).get("normal")
    if est and est["refusals"]:  # the estimator said no: where, the told normal held
        click.echo(f"surface estimate: refused {est['refusals']} period(s) in contact, the told normal held there "
                   f"(last: {est['last_refusal']})", err=True)
    written = [log]
    if res.trace is not None and len(res.trace.t) > 1:
        written.append(plot_arm_run(res.trace, out / f"{sc.name}.png", title=sc.name))
    written.append(mcap_to_csv(log, out / f"{sc.name}.csv"))
    if res.surface is not None:  # workpiece.learn_surface: the next pass can be told it
        if res.surface.points:
            written.append(res.surface.save(out / f"{sc.name}-surface.csv"))
        else:
            click.echo("no surface learned: no contact point was taken", err=True)
    for p in written:
        click.echo(f"wrote {p}", err=True)
    _write_json(json_path, "run", res.to_dict())


@cli.command()
@click.argument("scenario", shell_complete=_complete_scenario)
@_set_option
@_json_option
@click.option("--plot", "plot_path", type=click.Path(dir_okay=False), help="Write a figure (PNG).")
@click.option("--log", "log_path", type=click.Path(dir_okay=False),
              help="Write the time series as it runs: MCAP (.mcap, opens in Foxglove) or CSV (.csv).")
def simulate(scenario: str, sets: Sequence[str], json_path: str | None, plot_path: str | None,
             log_path: str | None) -> None:
    """Simulate SCENARIO (a TOML file or a built-in name) and print its metrics."""
    if plot_path and not plot_path.lower().endswith(".png"):
        raise ForcetrackError(f"--plot {plot_path!r}: must be a .png file")
    _simulate_and_report(_load(scenario, sets), plot_path, log_path, json_path, "simulate")


def _simulate_and_report(sc: Any, plot_path: str | Path | None, log_path: str | Path | None,
                         json_path: str | None, command: str) -> None:
    """Simulate, print the metrics, write the figure, the log (as the run goes) and the JSON."""
    from .run import simulate as _simulate

    if log_path is not None:
        Path(log_path).parent.mkdir(parents=True, exist_ok=True)
    stop = None
    try:
        with _progress(sc.name) as progress:
            res = _simulate(sc, trace=plot_path is not None, log=log_path, progress=progress)
    except SafetyStop as exc:  # report what was measured up to the stop, then exit 3
        if exc.partial is None:
            raise
        res, stop = exc.partial, exc
    _print_metrics(sc.name, res.metrics)
    if plot_path:
        from .plots import plot_run

        click.echo(f"wrote {plot_run(res.trace, plot_path, title=sc.name, F_d=sc.controller.F_d)}", err=True)
    if log_path:
        click.echo(f"wrote {log_path}", err=True)
    _write_json(json_path, command, res.to_dict())
    if stop is not None:
        raise stop


@cli.command()
@click.argument("scenario", shell_complete=_complete_scenario)
@_set_option
@_json_option
def stability(scenario: str, sets: Sequence[str], json_path: str | None) -> None:
    """Stability of SCENARIO's loop (a TOML file or a built-in name): Sect. 3.3 as written, and the
    sampled loop that really runs (on an arm, with its servo measured by a step test first)."""
    from .analysis.stability import stability_report

    sc = _load(scenario, sets)
    if sc.robot.plant == "axis":
        report = stability_report(sc)
    else:  # the arm's servo measured by a step test on the arm itself, then the loop analysed with it
        from .analysis.servo import arm_stability_report

        report = arm_stability_report(sc)
    click.echo(f"{sc.name}:")
    for key, value in report.items():
        click.echo(f"  {key:<36} {_short(value)}")
    _write_json(json_path, "stability", {"scenario": sc.name, **report, "config": sc.to_dict()})


def _interrupt(signum: int, frame: Any) -> None:
    """SIGTERM as Ctrl-C: the server holds the arm and closes."""
    raise KeyboardInterrupt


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
@click.option("--reproduction", "reproduction_path", type=click.Path(dir_okay=False), default=None,
              help="The REPRODUCTION.md whose block for this study is regenerated (the repository's: "
                   "--reproduction REPRODUCTION.md) [default: OUT/REPRODUCTION.md].")
def reproduce(study: str, out_dir: str | None, reproduction_path: str | None) -> None:
    """Reproduce a study of the paper: figures, a metrics table, and its block of a REPRODUCTION.md
    (in the output folder unless --reproduction names the file), and OUT/STUDY.html (the block
    and the study's figures, interactive)."""
    import importlib

    module = "bench" if study == "section6" else study
    fn = getattr(importlib.import_module(f".experiments.{module}", __package__), f"reproduce_{study}")
    out = Path(out_dir) if out_dir else DEFAULT_OUT / study
    with _progress(study) as progress:
        result = fn(out, reproduction_path=reproduction_path, progress=progress)
    click.echo(str(result))
    md = Path(reproduction_path) if reproduction_path else out / "REPRODUCTION.md"
    click.echo(f"wrote {md}", err=True)
    from .experiments.study_pages import write_study_page

    # the page goes to the output folder, even when --reproduction names a file elsewhere
    click.echo(f"wrote {write_study_page(study, result, md, out / f'{study}.html')}", err=True)


@cli.command()
@click.argument("scenario", shell_complete=_complete_scenario)
@click.option("--grid", "grids", multiple=True, metavar="KEY=a:b:n|KEY=v1,v2,...",
              help="A numeric key to vary (repeatable): n points from a to b (linspace), or a list; several "
                   "give their Cartesian product.")
@click.option("--random", "random_n", type=int, default=None, metavar="N",
              help="Draw N members uniformly within each a:b (a list: one of its values) instead of the grid.")
@click.option("--seed", type=int, default=None, help="Seed of the --random draws and of the members' run.seed "
              "(member m: 2**32 SEED + m) [default: the scenario's run.seed].")
@click.option("--common-noise", is_flag=True, help="Every member with the scenario's run.seed: one noise "
              "realisation for all (compares designs on the same noise).")
@click.option("--jobs", type=int, default=1, show_default=True, help="Worker processes (local) or CPUs of a "
              "local Ray.")
@click.option("--engine", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="Run the tasks here or on Ray (the cluster extra).")
@click.option("--address", default=None, metavar="HOST:PORT", help="--engine ray: the Ray cluster's head "
              "(HOST:6379) [default: a local Ray].")
@click.option("--chunk", type=int, default=None, help="Members per task and per part file [default: 10000 on "
              "the axis, 1 on an arm].")
@click.option("--out", "out_dir", type=click.Path(file_okay=False), required=True,
              help="Folder for results.parquet, results.csv, parts/ and sweep.json; rerun with the same "
                   "folder and arguments to resume.")
@click.option("--yes", is_flag=True, help="Run more than 1,000,000 members on the axis or 10,000 on an arm.")
@click.option("--kernel", type=click.Choice(["numpy", "numba", "auto"]), default="numpy", show_default=True,
              help="The axis batches: numpy (the reference), numba (compiled, the same numbers; compiles in "
                   "about 15 s a process: pip install 'forcetrack[fast]'), or auto (numba where installed and "
                   "it covers the scenario, else numpy).")
@_set_option
def sweep(scenario: str, grids: Sequence[str], random_n: int | None, seed: int | None, common_noise: bool,
          jobs: int, engine: str, address: str | None, chunk: int | None, out_dir: str, yes: bool,
          kernel: str, sets: Sequence[str]) -> None:
    """Run SCENARIO (a TOML file or a built-in name) over a grid or random draws of numeric keys;
    results stream to OUT/results.parquet and OUT/results.csv, one row a member (docs/sweep.md)."""
    from . import sweep as S

    sc = _load(scenario, sets)
    plan = S.plan_sweep(sc, grids, random=random_n, seed=seed, common_noise=common_noise, yes=yes,
                        source=scenario, sets=sets)
    args = {"scenario": scenario, "set": list(sets), "grid": list(grids), "random": random_n, "seed": seed,
            "common_noise": common_noise, "jobs": jobs, "engine": engine, "address": address, "chunk": chunk,
            "kernel": kernel}
    with _progress(f"sweep {sc.name}") as progress:
        res = S.run_sweep(plan, out_dir, jobs=jobs, engine=engine, address=address, chunk=chunk, kernel=kernel,
                          progress=progress, arguments=args)
    click.echo(f"sweep {sc.name}: {res.members} members: {res.done} run now, {res.skipped} skipped (done before), "
               f"{res.stopped} stopped by the supervisor, {res.refused} refused; wall time {res.wall_time:.3g} s")
    if res.best is None:
        click.echo("best member: none (no member has a finite force_error_rms)")
    else:
        b = res.best
        keys = ", ".join(f"{k} = {b[k]!r}" for k in dict.fromkeys([*plan.keys, "run.seed"]))
        click.echo(f"best member by force_error_rms: {b['member']} ({keys}): {b['force_error_rms']:.6g} N")
        click.echo(f"  {res.reproduce}")
    for f in res.files:
        click.echo(f"wrote {f}{'/' if f.is_dir() else ''}", err=True)


@cli.command()
@click.option("--plant", type=click.Choice(["axis", "ur5e"]), default="axis", show_default=True)
@click.option("--quick", is_flag=True, help="Short runs (under two minutes on the axis).")
@_json_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=str(DEFAULT_OUT / "bench"),
              show_default=True, help="Folder for the Markdown report (and, with --tune, tuned.toml).")
@click.option("--markdown", "md_path", type=click.Path(dir_okay=False), default=None,
              help="Write the Markdown report to this file instead (the repository's: --markdown "
                   "BENCHMARKS.md) [default: OUT/BENCHMARKS.md; OUT/BENCHMARKS-ur5e.md for the arm].")
@click.option("--tune", is_flag=True, help="Re-tune every law on the plant's tuning set first, write the "
              "values to OUT/tuned.toml (OUT/tuned-ur5e.toml for the arm) and run the benchmark with them.")
@click.option("--tuned", "tuned_path", type=click.Path(dir_okay=False), default=None,
              help="Read the tuned values from this file (as --tune writes it) [default: the packaged ones].")
def bench(plant: str, quick: bool, json_path: str | None, out_dir: str, md_path: str | None, tune: bool,
          tuned_path: str | None) -> None:
    """Every law on the benchmark catalog, in the same runs: metrics, Table 2, a BENCHMARKS.md and
    OUT/BENCHMARKS.html (its tables and interactive figures)."""
    from .experiments import bench as B

    if tune and tuned_path:
        raise ForcetrackError("bench: --tune writes new tuned values and --tuned reads old ones; give one")
    out = Path(out_dir)
    if tune:
        with _progress("tune") as progress:
            tuned = B.tune(progress=progress, plant=plant)
        tuned_path = str(B.write_tuned(tuned, out / B.TUNED_FILES[plant], plant))
        click.echo(f"wrote {tuned_path}", err=True)
    with _progress("bench") as progress:
        res = B.run_bench(plant, quick=quick, progress=progress, tuned_path=tuned_path)
    md = Path(md_path) if md_path else out / ("BENCHMARKS.md" if plant == "axis" else f"BENCHMARKS-{plant}.md")
    md.parent.mkdir(parents=True, exist_ok=True)
    cmd = ("forcetrack bench" + (f" --plant {plant}" if plant != "axis" else "") + (" --quick" if quick else "")
           + (f" --tuned {tuned_path}" if tuned_path and not tune else "") + (" --tune" if tune else "")
           + (f" --markdown {md_path}" if md_path else ""))
    click.echo(f"wrote {B.write_benchmarks_md(res, md, cmd)}", err=True)
    from .experiments.study_pages import write_bench_page

    # the page goes to the output folder, even when --markdown names a file elsewhere
    click.echo(f"wrote {write_bench_page(res, md, out / md.with_suffix('.html').name)}", err=True)
    for line in B.claims(res):
        click.echo(line)
    click.echo(str(res))
    _write_json(json_path, "bench", res.to_dict())


class _NoFeasible(click.ClickException):
    """tune found no trial that meets the margins: one line, exit code 1 (the search ran; its
    outputs are written)."""

    exit_code = 1


@cli.command("tune")
@click.argument("scenarios", nargs=-1, required=True, shell_complete=_complete_scenario)
@click.option("--keys", default="controller.B_r", show_default=True, metavar="KEY[,KEY...]",
              help="The [controller] gains to tune, comma-separated, e.g. controller.B_r,controller.K_r.")
@click.option("--range", "ranges", multiple=True, metavar="KEY=LO:HI[:log|lin]",
              help="A key's range (repeatable), in its unit; log-sampled when LO > 0 [default: a decade either "
                   "side of the scenario's value, within the key's bounds].")
@click.option("--objective", type=click.Choice(["mean", "max"]), default="mean", show_default=True,
              help="force_error_rms averaged over the scenarios, or the worst.")
@click.option("--min-phase-margin", "min_pm", type=float, default=45.0, show_default=True,
              help="Every scenario's loop needs at least this phase margin (deg).")
@click.option("--min-gain-margin-db", "min_gm", type=float, default=6.0, show_default=True,
              help="Every scenario's loop needs at least this gain margin (dB).")
@click.option("--trials", type=int, default=64, show_default=True, help="Candidates evaluated in all.")
@click.option("--seed", type=int, default=0, show_default=True, help="Seed of the sampler (the noise is run.seed).")
@_set_option
@_json_option
@click.option("--out", "out_dir", type=click.Path(file_okay=False), default=str(DEFAULT_OUT / "tune"),
              show_default=True, help="Folder for tune.png and tune.html.")
def tune_command(scenarios: Sequence[str], keys: str, ranges: Sequence[str], objective: str, min_pm: float,
                 min_gm: float, trials: int, seed: int, sets: Sequence[str], json_path: str | None,
                 out_dir: str) -> None:
    """The gains that minimise the force error over the SCENARIOs (TOML files or built-in names; on
    the axis or an arm) with every loop stable at the minimum margins (docs/tune.md). Prints the best gains, their
    error and margins; writes OUT/tune.png and OUT/tune.html (error against margins, every trial).
    Exit code 1 when no trial meets the margins."""
    from . import tuning as T

    parsed: dict[str, tuple[float, float, bool | None]] = {}
    for text in ranges:
        key, lo, hi, log = T.parse_range(text)
        if key in parsed:
            raise ForcetrackError(f"tune: --range {key}: given twice")
        parsed[key] = (lo, hi, log)
    scs = [_load(s, sets) for s in scenarios]
    with _progress("tune") as progress:
        res = T.tune(scs, keys, parsed, objective=objective, min_phase_margin=min_pm, min_gain_margin_db=min_gm,
                     trials=trials, seed=seed, progress=progress)
    for line in T.summary_lines(res, scenarios, sets):
        click.echo(line)
    out = Path(out_dir)
    click.echo(f"wrote {T.plot_tune(res, out / 'tune.png')}", err=True)
    click.echo(f"wrote {T.write_tune_page(res, out / 'tune.html')}", err=True)
    _write_json(json_path, "tune", res.to_dict())
    if res.best is None:
        raise _NoFeasible(f"tune: no trial of {len(res.trials)} meets phase margin >= {min_pm:g} deg and gain margin "
                          f">= {min_gm:g} dB on every scenario (nearest: trial {res.best_infeasible.index}: "
                          f"{res.best_infeasible.why}); lower the minimums, widen the ranges or tune other keys")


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
@click.argument("log", type=click.Path(dir_okay=False))
@click.option("-o", "--out", "out_html", type=click.Path(dir_okay=False), default=None,
              help="The HTML page to write [default: LOG with .html].")
def report(log: str, out_html: str | None) -> None:
    """One self-contained HTML page of a run's log (MCAP or CSV): interactive force, error and
    position plots with the phases and any safety stop, the metrics, the scenario (docs/report.md)."""
    from .report import write_report

    click.echo(f"wrote {write_report(log, out_html)}", err=True)


@cli.command()
@click.option("--json", "json_path", type=click.Path(dir_okay=False), help="Write the table as JSON.")
def uncertainty(json_path: str | None) -> None:
    """The uncertainty analysis of Eqs. 39-41: Table 1 rebuilt from the paper's sensor specifications."""
    from .analysis.uncertainty import format_table1_markdown, table1

    rows = table1()
    click.echo(format_table1_markdown(rows))
    _write_json(json_path, "uncertainty", {"rows": rows})


@cli.command()
@click.option("-o", "--out", "out_path", type=click.Path(dir_okay=False), default=None,
              help="Write it to this file [default: print it].")
def layout(out_path: str | None) -> None:
    """The Foxglove layout for run logs and the live view (force, position, phase, 3D): import it
    in Foxglove (Layouts -> Import from file)."""
    from .view.layout import layout_json

    text = layout_json()
    if out_path is None:
        click.echo(text, nl=False)
        return
    if not out_path.lower().endswith(".json"):
        raise ForcetrackError(f"layout -o {out_path!r}: a Foxglove layout file ends in .json")
    Path(out_path).parent.mkdir(parents=True, exist_ok=True)
    Path(out_path).write_text(text, encoding="utf-8")
    click.echo(f"wrote {out_path}", err=True)


@cli.command()
def scenarios() -> None:
    """List the built-in scenarios (every command takes them by name, from any folder)."""
    from .scenario import builtin_scenarios, load_builtin_scenario

    for name in builtin_scenarios():
        sc = load_builtin_scenario(name)
        click.echo(f"{name:<24} {sc.robot.plant:<5} law {sc.controller.law}, F_d {sc.controller.F_d:g} N, "
                   f"{sc.run.duration:g} s")


@cli.command()
@click.option("--markdown", is_flag=True, help="As a Markdown table (the one in docs/scenarios.md).")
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
        from .render import check_gl_environment

        check_gl_environment()
        cli.main(args=list(argv) if argv is not None else None, prog_name="forcetrack",
                 standalone_mode=False)
    except SafetyStop as exc:  # before ForcetrackError: a lost link is both
        click.echo(f"forcetrack: {exc}", err=True)
        return 3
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
