"""``python -m prefstudy``: the command line of the runner, the sweep and the runner's
children."""

from __future__ import annotations

import argparse
import functools
import os
import signal
import sys
import time
from pathlib import Path

from ..core.artifacts import PROJECT_ROOT
from ..core.config import load_config
from ..core.errors import PrefstudyError
from ..core.lifetime import PARENT_ENV, die_with_parent
from .children import RUNNER_ENV
from .runner import REPORT_NOTEBOOK, RUNS_ROOT, _interrupted_status, execute_stage, run_chain, terminate_as_interrupt


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m prefstudy")
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="execute the notebook chain with papermill")
    sweep = sub.add_parser("sweep", help="the same, with the training runs as tasks of Ray (embedded, or a cluster)")
    for parser_ in (run, sweep):
        parser_.add_argument("--config", required=True, type=Path)
        parser_.add_argument("--from", dest="start")
        parser_.add_argument("--to", dest="stop")
        parser_.add_argument("--force", action="store_true", help="rerun stages even when their artifacts are fresh")
        parser_.add_argument("--publish", action="store_true", help="copy the executed notebooks back to notebooks/")
        parser_.add_argument("--runs-dir", type=Path, default=RUNS_ROOT,
                             help="where executed notebooks go (default: runs/ at the project root)")
        parser_.add_argument("--cell-timeout", type=int, help="seconds a notebook cell may run (default: 1800, "
                             "and no limit for the training notebook's, which its patience and max_epochs end)")
    sweep.add_argument("--address", help="join this Ray cluster (e.g. HEAD:6379) instead of starting Ray on this machine")
    execute = sub.add_parser("execute", help="(internal) execute one notebook; the runner's child process")
    execute.add_argument("notebook", type=Path)
    execute.add_argument("output", type=Path)
    execute.add_argument("config", type=Path)
    execute.add_argument("timeout", type=lambda text: None if text == "none" else int(text))
    execute.add_argument("model", nargs="?")
    sessions = sub.add_parser("sessions", help="a study with people: its page and its saved sessions")
    sessions.add_argument("action", choices=["export", "page", "serve", "assumed-beta"],
                          help="export: every complete, valid session to one CSV; page: the notebook Voila serves; "
                               "serve: that notebook served (make session): storyboards drawn ahead, one shared model process, Voila; "
                               "assumed-beta: how often the page's guess is right and doubtful, for simulated users, "
                               "under each assumed β (--out: the markdown file whose table to rewrite)")
    sessions.add_argument("--sessions", type=int, default=200, help="assumed-beta: simulated sessions per user and assumed β")
    sessions.add_argument("--seed", type=int, default=0, help="assumed-beta: the seed of the simulated users")
    sessions.add_argument("--config", type=Path, help="the study (export; page: its consent text is checked)")
    sessions.add_argument("--out", type=Path, help="the file to write (export: default data/<config>/sessions.csv; the skipped "
                          "sessions, each with its reason, go beside it as <stem>.skipped.csv)")
    sessions.add_argument("--include-incomplete", action="store_true",
                          help="export: the incomplete sessions too (column complete tells them apart)")
    sessions.add_argument("--include-experimenter", action="store_true", help="export: the experimenter's sessions too")
    sessions.add_argument("--strategy", help="page: how the page chooses each next query (default: notebook 09's, "
                          "information_gain; learned_information_gain chooses on the learned posterior)")
    sessions.add_argument("--assumed-beta", help="page: the β the page's posterior assumes (default: notebook 09's, 0.5)")
    sessions.add_argument("--port", type=int, default=8866, help="serve: the port on 127.0.0.1")
    sessions.add_argument("--pool", type=int, default=2, help="serve: kernels started ahead, each waiting for a visitor (0: none)")
    sessions.add_argument("--refill-s", type=float, default=1.0, help="serve: seconds after a visitor takes a started kernel "
                          "before its replacement starts (a replacement's start slows the visitors of that moment: for many "
                          "participants at once, a pool as large as the wave and a refill after it)")
    sessions.add_argument("--episode", type=int, default=0, help="serve: the page's episode, whose storyboards are drawn ahead "
                          "(notebook 09's, 0)")
    sub.add_parser("scaling", help="collect the scaling study (configs/scaling_*.yaml) into figures/scaling/")
    report = sub.add_parser("report", help="notebook 10 (against the paper) from the committed studies, into runs/report/")
    report.add_argument("--publish", action="store_true", help="copy the executed notebook back to notebooks/")
    report.add_argument("--runs-dir", type=Path, default=RUNS_ROOT)
    report.add_argument("--cell-timeout", type=int, default=600)
    return parser


def _sessions(args: argparse.Namespace) -> None:
    if args.action == "assumed-beta":
        from ..session.assumed_beta import assumed_beta_block, with_table

        if args.config is None:
            raise PrefstudyError("sessions assumed-beta: give the study's --config (e.g. configs/default.yaml)")
        block = assumed_beta_block(_project_path(args.config), args.episode, args.sessions, args.seed)
        if args.out is None:
            print(block)
            return
        try:
            args.out.write_text(with_table(args.out.read_text(), block))
        except (OSError, ValueError) as error:
            raise PrefstudyError(f"sessions assumed-beta: {args.out}: {error}") from None
        print(f"wrote the assumed-beta table into {args.out}")
        return
    if args.action == "export":
        from ..session.study import export_sessions

        if args.config is None:
            raise PrefstudyError("sessions export: give the study's --config (e.g. configs/default.yaml)")
        from ..session.export import skipped_path

        out, counts = export_sessions(load_config(args.config), args.out, args.include_incomplete, args.include_experimenter)
        print(f"wrote {out}: " + ", ".join(f"{n} {what}" for what, n in counts.items())
              + f"; the skipped sessions, each with its reason: {skipped_path(out)}")
        return
    from ..session.page import write_participant_notebook
    from ..session.page_text import consent_html

    if args.config is not None:  # a consent text that cannot be shown fails here, not in a participant's page
        load_config(args.config)
        consent_html(args.config)
    out = args.out or RUNS_ROOT / "session" / "09_query_session.ipynb"
    config = None if args.config is None else _project_path(args.config)
    print(f"wrote {write_participant_notebook(PROJECT_ROOT / 'notebooks/09_query_session.ipynb', out, args.strategy, args.assumed_beta, config)}")
    if args.action == "serve":
        _serve(args, out)


def _project_path(path: Path) -> str:
    """``path`` as the page's ``config`` parameter reads it: relative to the project's root
    (where Voilà runs) when it lies under it."""
    resolved = path.resolve()
    return str(resolved.relative_to(PROJECT_ROOT)) if resolved.is_relative_to(PROJECT_ROOT) else str(resolved)


def _serve(args: argparse.Namespace, notebook: Path) -> None:
    from ..session.serving import draw_page_storyboards, page_server, port_in_use

    if args.config is None:
        raise PrefstudyError("sessions serve: give the study's --config (e.g. configs/default.yaml)")
    if port_in_use(args.port):  # before the storyboards: a busy port is known at once
        raise PrefstudyError(f"sessions serve: port {args.port} on 127.0.0.1 is in use (another page server?); "
                             "stop what listens there, or give another --port")
    signal.signal(signal.SIGTERM, terminate_as_interrupt)  # kill (SIGTERM) stops the servers as Ctrl-C does
    started = time.perf_counter()
    drawn, shown = draw_page_storyboards(args.config, args.episode)
    print(f"storyboards of episode {args.episode}: {shown} queries, {drawn} drawn now ({time.perf_counter() - started:.0f} s), "
          "the others read from data/<study>/storyboards/")
    with page_server(notebook, args.port, args.pool, output=None, refill_s=args.refill_s) as server:
        print(f"Query session: open http://127.0.0.1:{server.port}/ in a browser (Ctrl-C stops the server)", flush=True)
        try:
            code = server.voila.wait()
        except KeyboardInterrupt:  # Ctrl-C or SIGTERM: the servers stop, as asked
            return
    if server.failure is not None:
        raise PrefstudyError(f"sessions serve: {server.failure}")
    raise PrefstudyError(f"sessions serve: the page server (Voilà) ended with code {code}; start it again (make session)")


def _scaling(args: argparse.Namespace) -> None:
    from ..evaluation.scaling import SCALING_CONFIGS, SCALING_CSV, write_scaling

    table, kept = write_scaling(sorted(PROJECT_ROOT.glob(SCALING_CONFIGS)))
    if table.empty:
        raise PrefstudyError(f"no scaling run has data here and {SCALING_CSV} is missing: train one with "
                             "python -m prefstudy sweep --config configs/scaling_m30k_default_p60.yaml --to 05")
    where = SCALING_CSV.relative_to(PROJECT_ROOT)
    print(f"wrote {where} and its figure: {len(table) - len(kept)} rows from the data here, "
          f"{len(kept)} from the committed CSV (their data are absent here{': ' + ', '.join(kept) if kept else ''})")


def _report(args: argparse.Namespace) -> None:
    from .publish import publish_notebook

    notebook = PROJECT_ROOT / "notebooks" / REPORT_NOTEBOOK
    executed = args.runs_dir / "report" / REPORT_NOTEBOOK
    print(f"running {REPORT_NOTEBOOK}", flush=True)
    execute_stage(notebook, executed, Path("configs/default.yaml"), args.cell_timeout)
    print(f"executed: {executed}")
    if args.publish:
        publish_notebook(executed, notebook)


def _execute(args: argparse.Namespace) -> None:
    die_with_parent(int(os.environ.get(RUNNER_ENV, "0")) or None)  # the runner's pid
    os.environ[PARENT_ENV] = str(os.getpid())  # the kernel dies with this process in turn
    execute_stage(args.notebook, args.output, args.config, args.timeout, None if args.model is None else {"model": args.model})


def _run(args: argparse.Namespace) -> None:
    signal.signal(signal.SIGTERM, terminate_as_interrupt)
    run_models = None
    if args.command == "sweep":
        from .sweep import ray_stage  # Ray is imported only for a sweep

        run_models = functools.partial(ray_stage, address=args.address)
    run_chain(args.config, args.start, args.stop, args.force, args.publish, args.runs_dir, args.cell_timeout, run_models)


COMMANDS = {"run": _run, "sweep": _run, "execute": _execute, "sessions": _sessions, "scaling": _scaling, "report": _report}


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        COMMANDS[args.command](args)
    except PrefstudyError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return _interrupted_status()
    return 0
