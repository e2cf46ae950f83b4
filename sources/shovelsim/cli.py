"""Command line: ``shovelsim COMMAND`` (see ``shovelsim --help``)."""

from __future__ import annotations

import argparse
import contextlib
import os
import sys
from pathlib import Path


def _overrides(items: list[str]) -> dict:
    """--set fmu.var=value: numbers, true/false and strings."""
    import tomllib
    out = {}
    for item in items:
        if "=" not in item:
            raise ValueError(f"--set {item!r}: expected FMU.VARIABLE=VALUE")
        key, text = item.split("=", 1)
        try:
            out[key] = tomllib.loads(f"v = {text}")["v"]
        except tomllib.TOMLDecodeError:
            out[key] = text
    return out


# Exit codes: what a CI job tells apart. argparse's own usage errors exit 2.
EXIT_OK = 0
EXIT_ERROR = 1       # bad input, a failed run, a refused folder: nothing to judge
EXIT_BREACHED = 3    # a verdict: a threshold breached, a significant change against the baseline, a regression
EXIT_EPILOG = ("exit codes: 0 done (thresholds hold); 1 an error (bad input, a failed run: one line on stderr says "
               "which); 2 a usage error; 3 a threshold breached, a significant change against --baseline, or a "
               "regression against the goldens; "
               "130/143 interrupted (Ctrl-C, SIGTERM)")

ENGINES = ("auto", "container", "master", "libcosim")  # shovelsim.sim.engine.ENGINES, without importing fmpy
ENGINE_HELP = ("auto (default): the scenario as one FMU container wherever it can be contained, else the Python "
               "master; master: the Python master, every tick visible (debugging); libcosim: its SSP export in "
               "libcosim, an independent host (cross-checks)")


def _version() -> str:
    """The package and its version, as every model description's generationTool names it."""
    from shovelsim import version
    return f"shovelsim {version()}"


def parser() -> argparse.ArgumentParser:
    """The commands and their options."""
    top = argparse.ArgumentParser(prog="shovelsim", description="On-shovel payload estimation toolkit",
                                  epilog=EXIT_EPILOG)
    top.add_argument("--version", action="version", version=_version())
    top.add_argument("-v", "--verbose", action="store_true",
                     help="also every message the FMUs log (info and warnings), on stderr")
    top.add_argument("-q", "--quiet", action="store_true",
                     help="no progress bars and no report on stdout: errors and warnings only (the files as always)")
    top.add_argument("--log-file", type=Path, default=None, metavar="FILE",
                     help="also write what the command prints, and with -v the FMUs' messages, to FILE")
    sub = top.add_subparsers(dest="command", required=True)

    p = sub.add_parser("run", help="run a scenario: results.csv, summary.json and plots (make run)")
    p.add_argument("scenario", type=Path, help="scenario TOML, e.g. scenarios/truck-loading.toml")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/<scenario name>/)")
    p.add_argument("--set", action="append", default=[], metavar="FMU.VAR=VALUE",
                   help="override a parameter, e.g. --set loadpin.noise_rms=0 (repeatable)")
    p.add_argument("--engine", choices=ENGINES, default="auto", help=ENGINE_HELP)
    p.add_argument("--no-plots", dest="plots", action="store_false",
                   help="write results.csv and summary.json only (the plots take about as long as the rigid run)")

    p = sub.add_parser("campaign", help="run a regression campaign, write its report, check its thresholds")
    p.add_argument("file", type=Path, help="campaign TOML, e.g. scenarios/campaigns/default.toml")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default out/campaigns/<name>/, with --runs out/campaigns/<name>-<N>-runs/)")
    p.add_argument("--runs", type=int, default=None, metavar="N",
                   help="N runs instead of the file's campaign.runs: its first runs and more of the same sample")
    p.add_argument("--workers", type=int, default=None, help="parallel runs (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run on an existing Dask cluster (scheduler address)")
    p.add_argument("--engine", choices=ENGINES, default="auto", help=ENGINE_HELP)

    p = sub.add_parser("regress", help="run a regression suite of scripted cycles against its golden results")
    p.add_argument("suite", type=Path, help="suite TOML, e.g. scenarios/suites/cycles.toml")
    p.add_argument("--out", type=Path, default=None, help="output folder (default out/regress/<suite name>/)")
    p.add_argument("--set", action="append", default=[], metavar="FMU.VAR=VALUE",
                   help="override a parameter in every case, e.g. --set plant.dipper_mass=50500 (repeatable)")
    p.add_argument("--update", action="store_true",
                   help="write this run's results as the goldens and print what changed (case, quantity, old, new)")
    p.add_argument("--quick", action="store_true", help="only the cases marked quick = true")
    p.add_argument("--case", action="append", default=[], metavar="NAME", help="only this case (repeatable)")
    p.add_argument("--workers", type=int, default=None, help="parallel cases (default: all cores)")
    p.add_argument("--dask", default=None, metavar="ADDRESS", help="run on an existing Dask cluster (scheduler address)")
    p.add_argument("--engines", default="auto", metavar="LIST",
                   help="engines to run every case on, comma-separated (auto, container, master, libcosim): the first one's "
                        "results are compared with the goldens, the others' with the first's (a cross-check)")

    p = sub.add_parser("check", help="check a scenario, campaign or suite file (and --set values) without running it")
    p.add_argument("file", type=Path, help="a scenario, campaign or suite TOML")
    p.add_argument("--set", action="append", default=[], metavar="FMU.VAR=VALUE",
                   help="a scenario's parameter override, checked as run would (repeatable)")

    p = sub.add_parser("report", help="write the accuracy report of a campaign folder")
    p.add_argument("dir", type=Path)
    p.add_argument("--baseline", type=Path, default=None, metavar="OLD_DIR",
                   help="compare against an earlier campaign folder of the same file; exit 3 on a significant change")

    p = sub.add_parser("export-ssp", help="write a scenario as SSP (SystemStructure.ssd, FMUs, parameter bindings)")
    p.add_argument("scenario", type=Path)
    p.add_argument("out", type=Path, help="the .ssp file to write")

    p = sub.add_parser("export-fmu", help="write a scenario as one FMI co-simulation FMU (an FMU container)")
    p.add_argument("scenario", type=Path)
    p.add_argument("out", type=Path, help="the .fmu file to write")
    p.add_argument("--set", action="append", default=[], metavar="FMU.VAR=VALUE",
                   help="override a parameter before exporting (repeatable)")

    p = sub.add_parser("fmu-env", help="the environment a C host (fmusim, a vendor tool) needs to load an FMU")
    p.add_argument("fmu", type=Path, help="an FMU, e.g. fmus/fmi2/ShovelPlantExudyn.fmu")

    p = sub.add_parser("loadpin-demo", help="run the load-pin chain over a scripted rope force (make loadpin-demo)")
    p.add_argument("--out", type=Path, default=Path("out/loadpin-chain"), help="output folder")

    p = sub.add_parser("chain-error", help="where the load pin's rope-tension error comes from (noise off)")
    p.add_argument("--scenario", type=Path, default=Path("scenarios/truck-loading-exudyn.toml"))
    p.add_argument("--out", type=Path, default=Path("out/chain-error"), help="output folder")

    p = sub.add_parser("calibrate", help="regenerate the synthetic calibration table from the true pin")
    p.add_argument("--out", type=Path, default=None, help="CSV to write (default models/loadpin_calibration.csv)")

    p = sub.add_parser("alignment", help="rope-force error against pin mounting error (cf. report Figure 2.11)")
    p.add_argument("--out", type=Path, default=Path("out/alignment"), help="output folder")

    sub.add_parser("bench", help="benchmarks (make bench)")

    return top


def _run(args) -> int:
    from shovelsim.studies.report_run import run
    run(args.scenario, args.out, _overrides(args.set), engine=args.engine, progress=False if args.quiet else None,
        plots=args.plots)
    return 0


def _check(args) -> int:
    """What run or campaign checks before any work, alone: exit 0 and one line when the file would run."""
    from shovelsim.sim import scenario
    doc = scenario.read_toml(args.file, scenario.ScenarioError, "scenario, campaign or suite")
    if "suite" in doc:
        from shovelsim.studies import suite
        if args.set:
            raise suite.SuiteError(f"{args.file}: --set: give it to shovelsim regress (it applies to every case)")
        s = suite.load(args.file)
        missing = [n for n in s.cases if not s.golden_file(n).is_file()]
        print(f"{args.file}: a suite of {len(s.cases)} cases ({sum(c.quick for c in s.cases.values())} quick), "
              + (f"{len(missing)} without a golden in {s.golden} ({', '.join(missing[:3])})" if missing else
                 "every golden present"))
        return 0
    if "campaign" in doc:
        from shovelsim.studies import campaign
        if args.set:
            raise campaign.CampaignError(f"{args.file}: --set: a campaign varies its parameters under [vary]")
        c = campaign.load(args.file)
        print(f"{args.file}: a campaign of {c.runs} runs of {c.passes_per_run} pass(es) each, "
              f"{len(c.thresholds)} thresholds")
        return 0
    from shovelsim.sim import engine
    from shovelsim.studies.report_run import check_record
    sc = scenario.load(args.file, _overrides(args.set))
    check_record(sc)
    print(f"{args.file}: a scenario of {len(sc.fmus)} FMUs over {sc.stop_time:g} s, engine "
          f"{engine.choose(sc, 'auto')}")
    return 0


def _print_breached(breached) -> None:
    for line in breached:
        print(f"threshold breached: {line}", file=sys.stderr)


def _campaign(args) -> int:
    from shovelsim import files
    from shovelsim.studies import campaign, campaign_report
    if args.workers is not None and args.workers < 1:
        raise campaign.CampaignError(f"--workers {args.workers}: give 1 or more parallel runs")
    c = campaign.load(args.file)
    if args.runs is not None:
        c = campaign.with_runs(c, args.runs)
    out = args.out or Path("out") / "campaigns" / (c.name if args.runs is None else f"{c.name}-{c.runs}-runs")
    out = campaign.claim_folder(out, c.name)
    with files.FolderLock(out, "a campaign"):
        counts = campaign.run(c, out, workers=args.workers, dask_address=args.dask, engine=args.engine,
                              progress=not args.quiet)
        print(f"{c.name}: {counts['ran']} runs done, {counts['skipped']} already done, {counts['failed']} failed")
        _, breached = campaign_report.write(out, c.name, c.thresholds, c.passes_per_truck)
    print(f"wrote {out / 'report.html'}, {out / 'report.md'}")
    _print_breached(breached)
    return EXIT_ERROR if counts["failed"] else EXIT_BREACHED if breached else EXIT_OK


def _regress(args) -> int:
    from shovelsim import files
    from shovelsim.studies import regress, regress_report, suite
    if args.workers is not None and args.workers < 1:
        raise regress.RegressError(f"--workers {args.workers}: give 1 or more parallel cases")
    engines = tuple(e.strip() for e in args.engines.split(",") if e.strip())
    unknown = [e for e in engines if e not in ENGINES]
    if not engines or unknown or len(set(engines)) != len(engines):
        raise regress.RegressError(f"--engines {args.engines}: a comma-separated list of distinct engines out of "
                                   f"{', '.join(ENGINES)}")
    overrides = _overrides(args.set)
    if args.update and overrides:
        raise regress.RegressError("--update with --set would make goldens of a changed system: change the suite's "
                                   "cases (their set tables) instead")
    s = suite.load(args.suite)
    cases = regress.select(s, args.quick, args.case)
    if overrides:
        suite.check_overrides(s, cases, overrides)
    if not args.update:
        for name in cases:  # every golden readable before any case runs
            regress.read_golden(s.golden_file(name))
    out = files.claim_folder(args.out or Path("out") / "regress" / s.name, "regress")
    with files.FolderLock(out, "a regression suite"):
        files.mark(out, "regress", suite=s.name)
        outcome = regress.regress(s, out, cases, overrides, engines, args.update, args.workers, args.dask,
                                  progress=not args.quiet)
        written = regress_report.write(out, outcome, s.name, s.golden)
    for case, seconds in sorted(outcome.times.items()):
        print(f"{case}: {seconds:.1f} s")
    for check in (outcome.changes if args.update else []):
        print(f"changed: {check.case}: {check.quantity}: {check.message}")
    if args.update:
        print(f"updated {len(outcome.updated)} golden(s) in {s.golden}" if outcome.updated else
              "no golden updated: a case did not run")
    for check in outcome.regressed:
        print(f"regressed: {check.case}: {check.quantity}: {check.message}", file=sys.stderr)
    for case, error in sorted(outcome.errors.items()):
        print(f"case {case} did not run: {error}", file=sys.stderr)
    print(regress_report.verdict(outcome))
    print("wrote " + ", ".join(str(p) for p in written))
    return EXIT_ERROR if outcome.errors else EXIT_BREACHED if outcome.regressed else EXIT_OK


def _report(args) -> int:
    import contextlib
    from shovelsim import files
    campaign_folder = (args.dir / "campaign.json").is_file()  # not one: _report_locked says so in one line
    with files.FolderLock(args.dir, "a campaign") if campaign_folder else contextlib.nullcontext():
        return _report_locked(args)


def _report_locked(args) -> int:
    from shovelsim.studies import campaign, campaign_report
    info = _campaign_info(args.dir)
    if args.baseline is not None:
        old = _campaign_info(args.baseline)
        if old["name"] != info["name"]:
            raise campaign_report.ReportError(f"{args.baseline}: a campaign {old['name']!r}, not {info['name']!r}: "
                                              "a baseline must be an earlier run of the same campaign")
    c = campaign.load(info["file"])
    summary, breached = campaign_report.write(args.dir, c.name, c.thresholds, c.passes_per_truck, args.baseline)
    print(f"wrote {args.dir / 'report.html'}, {args.dir / 'report.md'}")
    if summary["runs"] == 0:
        print(f"shovelsim report: {args.dir}: no finished run to report on ({len(summary['failed_runs'])} failed or "
              "not run)", file=sys.stderr)
        return EXIT_ERROR
    _print_breached(breached)
    changed = []
    if summary["baseline"] is not None:
        changed = [c for c in summary["baseline"]["changes"] if c["significant"]]
        for c in changed:
            print(f"changed against the baseline: {c['statistic']} {c['baseline']:.3f} -> {c['now']:.3f} "
                  f"({c['z']:+.1f} standard errors)", file=sys.stderr)
        if not changed:
            print(f"no significant change against {args.baseline} "
                  f"({len(summary['baseline']['changes'])} statistics compared)")
    return EXIT_BREACHED if breached or changed else EXIT_OK


def _export_ssp(args) -> int:
    from shovelsim.sim import scenario, ssp
    print(f"wrote {ssp.export(scenario.load(args.scenario), args.out)}")
    return 0


def _export_fmu(args) -> int:
    from shovelsim.sim import export_fmu, scenario
    print(f"wrote {export_fmu.export(scenario.load(args.scenario, _overrides(args.set)), args.out)}")
    return 0


def _fmu_env(args) -> int:
    """Shell lines for a C host: a Python FMU needs this Python's library and packages; a C FMU nothing."""
    import shlex
    from shovelsim.sim.fmu import FmuError, c_host_environment, is_python_fmu
    if not args.fmu.is_file():
        raise FmuError(f"{args.fmu}: no such FMU")
    if not is_python_fmu(args.fmu):
        print(f"# {args.fmu}: a C FMU (libc and libm only): a C host needs nothing more")
        return EXIT_OK
    env = c_host_environment()
    if env is None:
        raise FmuError(f"{args.fmu}: a Python FMU, and this Python has no shared library (built without "
                       "--enable-shared): no C host can load it with this Python")
    print(f"# {args.fmu}: a Python FMU (pythonfmu); a C host loads it with this Python and its packages:")
    for name, value in env.items():
        print(f"export {name}={shlex.quote(value)}")
    return EXIT_OK


def _loadpin_demo(args) -> int:
    from shovelsim.studies.loadpin_chain import demo
    demo(args.out)
    return 0


def _chain_error(args) -> int:
    from shovelsim.studies.loadpin_chain import error_budget
    error_budget(args.scenario, args.out)
    return 0


def _calibrate(args) -> int:
    from shovelsim.studies import calibration
    path = calibration.write_csv(calibration.rig_readings(), args.out or calibration.CALIBRATION_CSV)
    kx, ky = calibration.least_squares_gains(path)
    print(f"wrote {path} (synthetic); least-squares gains Kx = {kx:.6g}, Ky = {ky:.6g} N per V/V")
    print("rebuild the processor to ship it: python -m shovelsim.codegen.build LoadPinProcessor")
    return 0


def _alignment(args) -> int:
    from shovelsim.studies.alignment import main as alignment_main
    alignment_main(args.out)
    return 0


def _bench(args) -> int:
    from shovelsim.qa.bench import main as bench_main
    bench_main()
    return 0


COMMANDS = {"run": _run, "campaign": _campaign, "regress": _regress, "check": _check, "report": _report, "export-ssp": _export_ssp,
            "export-fmu": _export_fmu, "fmu-env": _fmu_env, "loadpin-demo": _loadpin_demo, "chain-error": _chain_error,
            "calibrate": _calibrate, "alignment": _alignment, "bench": _bench}


KEPT = {"run": "nothing written; an earlier output folder is as it was",
        "regress": "the finished cases are kept in the output folder; run the same command again to resume",
        "export-ssp": "nothing written; an earlier file is as it was",
        "export-fmu": "nothing written; an earlier file is as it was"}


def main(argv: list[str] | None = None) -> int:
    from shovelsim.errors import raise_on_termination
    args = parser().parse_args(argv)
    raise_on_termination()  # SIGTERM ends a command as Ctrl-C does: the same cleanup, exit 143
    try:
        log = open(args.log_file, "a", encoding="utf-8") if args.log_file is not None else None
    except OSError as err:
        from shovelsim.files import reason
        print(f"shovelsim {args.command}: error: --log-file {args.log_file}: {reason(err)}", file=sys.stderr)
        return EXIT_ERROR
    with log if log else contextlib.nullcontext(), _output(args, log):
        return _main(args)


def _main(args) -> int:
    from shovelsim.errors import Terminated
    try:
        return COMMANDS[args.command](args)
    except KeyboardInterrupt as err:  # Ctrl-C, or SIGTERM (Terminated); CampaignInterrupted says what it kept
        from shovelsim.studies.campaign import CampaignInterrupted
        cause = err.__cause__ if isinstance(err, CampaignInterrupted) else err
        code = 128 + cause.signal if isinstance(cause, Terminated) else 130
        what = str(err) if isinstance(err, CampaignInterrupted) else f"interrupted: {KEPT.get(args.command, 'stopped')}"
        print(f"shovelsim {args.command}: {what}", file=sys.stderr)
        return code
    except RecursionError:
        print(f"shovelsim {args.command}: error: an input nested too deeply to read", file=sys.stderr)
        return EXIT_ERROR
    except Exception as err:  # one clear line for the user; the traceback is not for them
        from shovelsim.errors import ShovelsimError
        if isinstance(err, OSError) and not isinstance(err, ShovelsimError):
            from shovelsim.files import reason
            where = f"{err.filename}: " if err.filename else ""
            print(f"shovelsim {args.command}: error: {where}{reason(err)}", file=sys.stderr)
            return EXIT_ERROR
        if isinstance(err, (ShovelsimError, ValueError, ArithmeticError, MemoryError)):
            print(f"shovelsim {args.command}: error: {str(err).splitlines()[0] if str(err) else type(err).__name__}",
                  file=sys.stderr)
            return EXIT_ERROR
        raise


class _Tee:
    """A stream that also writes, line by line, to a log file (progress bars' redraws, lines with a carriage
    return, are left out of the file)."""

    def __init__(self, stream, log):
        self.stream, self.log = stream, log

    def write(self, text: str) -> int:
        if "\r" not in text:
            self.log.write(text)
            self.log.flush()
        return self.stream.write(text)

    def __getattr__(self, name):
        return getattr(self.stream, name)


@contextlib.contextmanager
def _output(args, log):
    """-q: stdout to nowhere (errors and warnings stay on stderr); a log file (--log-file): stdout and stderr copied
    into it; -v: the FMUs' messages (the logger "shovelsim.fmu") on stderr."""
    import logging
    fmu_log = logging.getLogger("shovelsim.fmu")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(message)s"))
    with contextlib.ExitStack() as stack:
        stdout = stack.enter_context(open(os.devnull, "w")) if args.quiet else sys.stdout
        if log is not None:
            stack.enter_context(contextlib.redirect_stderr(_Tee(sys.stderr, log)))
            stdout = _Tee(stdout, log)  # with -q: into the file only
        stack.enter_context(contextlib.redirect_stdout(stdout))
        if args.verbose:
            handler.setStream(sys.stderr)  # the redirected one: into the log file too
            fmu_log.addHandler(handler)
            fmu_log.setLevel(logging.DEBUG)
            stack.callback(fmu_log.removeHandler, handler)
        yield


def _campaign_info(folder: Path) -> dict:
    from shovelsim.studies.campaign_report import campaign_info
    return campaign_info(folder)


if __name__ == "__main__":
    sys.exit(main())
