"""The commands on a stored study: ``report``, ``export`` and ``dashboard``."""

from __future__ import annotations

import argparse

from halfcar_tune.cli._options import Commands, check_writable, port_number, seed_number
from halfcar_tune.errors import ParameterError

__all__ = ["register_dashboard", "register_export", "register_report"]


def _cmd_export(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.output.study_tables import write_study_csvs
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.store.storage import parse_storage
    from halfcar_tune.study.tables.results import pareto_frame, unverified_note

    parse_storage(args.storage)
    out = report_folder(args.study_name, args.out)
    study = load_existing_study(args.study_name, args.storage)
    check_writable(out)
    trials_csv, pareto_csv, trials = write_study_csvs(study, out)
    print(trials_csv)
    print(pareto_csv)
    note = unverified_note(study, pareto_frame(trials))
    if note is not None:
        print(note)
    return 0


# ----------------------------------------------------------------------------- report
def _cmd_report(args: argparse.Namespace) -> int:
    from halfcar_tune.output.folders import report_folder
    from halfcar_tune.study.store.opening import load_existing_study
    from halfcar_tune.study.store.storage import parse_storage

    parse_storage(args.storage)
    study = load_existing_study(args.study_name, args.storage)
    out = report_folder(args.study_name, args.out)
    from halfcar_tune.output.report import build_report, require_complete_trial

    require_complete_trial(study)  # before the folder is made
    check_writable(out)
    for p in build_report(study, out, seed=args.seed):
        print(p)
    return 0


def _cmd_dashboard(args: argparse.Namespace) -> int:
    from halfcar_tune.study.store.storage import parse_storage

    spec = parse_storage(args.storage)
    try:
        import optuna_dashboard
    except ImportError:
        raise ParameterError(
            "optuna-dashboard is not installed: pip install optuna-dashboard "
            "(or pip install 'halfcar-tune[dashboard]')"
        ) from None
    if spec.path is not None and not spec.path.is_file():
        raise ParameterError(f"--storage: {spec.path} does not exist (the dashboard shows an "
                             "existing storage; halfcar-tune run creates one)")
    _check_port_free(args.port)
    storage = spec.open()
    print(f"optuna-dashboard on http://127.0.0.1:{args.port}/ for {args.storage} (Ctrl-C stops)",
          flush=True)
    try:
        optuna_dashboard.run_server(storage, host="127.0.0.1", port=args.port)
    except OSError as exc:  # taken between the check and the server's own bind
        raise ParameterError(f"--port {args.port}: cannot listen on 127.0.0.1:{args.port}: "
                             f"{exc.strerror or exc}") from None
    return 0


def _check_port_free(port: int) -> None:
    """Raise ParameterError unless a server can listen on 127.0.0.1:``port``.

    The probe socket sets ``SO_REUSEADDR`` as the dashboard's server does, so connections
    of an earlier server still in TIME_WAIT do not count as "in use"; it is closed before
    the server starts.
    """
    import errno
    import socket

    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(("127.0.0.1", port))
            probe.listen(1)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise ParameterError(f"--port {port}: 127.0.0.1:{port} is in use") from None
            raise ParameterError(f"--port {port}: cannot listen on 127.0.0.1:{port}: "
                                 f"{exc.strerror or exc}") from None


def register_report(c: Commands) -> None:
    """Add ``report``."""
    p = c.add("report", "write the report of a study (Markdown, HTML, CSV, plots)")
    p.add_argument("--study-name", required=True, metavar="NAME", help=c.study_help)
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--out", metavar="DIR", help=c.out_help)
    p.add_argument("--seed", type=seed_number, default=0, metavar="N",
                   help="seed of the road for the time histories, a whole number >= 0 "
                   "(default 0)")
    p.set_defaults(func=_cmd_report)


def register_dashboard(c: Commands) -> None:
    """Add ``dashboard``."""
    p = c.add("dashboard", "live view of running studies (optuna-dashboard)")
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--port", type=port_number, default=8080, metavar="PORT",
                   help="TCP port on 127.0.0.1, 1 to 65535 (default 8080)")
    p.set_defaults(func=_cmd_dashboard)


def register_export(c: Commands) -> None:
    """Add ``export``."""
    p = c.add("export", "write trials.csv and pareto.csv of a study")
    p.add_argument("--study-name", required=True, metavar="NAME", help=c.study_help)
    p.add_argument("--storage", default=c.default_storage, metavar="URL", help=c.storage_help)
    p.add_argument("--out", metavar="DIR", help=c.out_help)
    p.set_defaults(func=_cmd_export)
