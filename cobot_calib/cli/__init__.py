"""The command line: thin click commands that parse arguments and call library functions. Each
command lives in a module of this package (or of its app) and is imported lazily, so
``pipeline --help`` is instant and a broken optional module cannot break the others.

Exit codes: 0 success, 1 some work failed (others completed), 2 usage / input / config error.
"""
from __future__ import annotations

import importlib
import sys
from pathlib import Path

import click

# name -> (module:attribute of a click.Command, one-line help shown by `pipeline --help`)
COMMANDS: dict[str, tuple[str, str]] = {
    "all": ("cobot_calib.cli.robots:all_command",
            "What `make all` runs: every stage that exists, on the default recordings."),
    "init": ("cobot_calib.cli.init:init_command",
             "Lay out a new project folder (configs/, raw/, .gitignore) for a lab's own recordings."),
    "fk": ("cobot_calib.cli.robots:fk_command",
           "Forward kinematics of a robot at one configuration: print the tool pose."),
    "robots": ("cobot_calib.cli.robots:robots_command",
               "Validate every robot config and export the nominal models (YAML + URDF)."),
    "export": ("cobot_calib.cli.robots:export_command",
               "Export a robot config or model.yaml as model.yaml and model.urdf."),
    "run": ("cobot_calib.cli.run:run_command",
            "Run the calibration DAG (sessions → datasets → validations → reports), incrementally."),
    "check": ("cobot_calib.cli.check:check_command",
              "Check recordings (rates, visibility, sync, joint coverage) without identifying."),
    "evaluate": ("cobot_calib.cli.evaluate:evaluate_command",
                 "Score any model.yaml on any session or dataset and print the error table."),
    "simulate": ("cobot_calib.simulate.cli:command",
                 "Generate realistic raw recordings (Motive CSV + joint logs) with ground truth."),
    "dualbase": ("cobot_calib.apps.dualbase.cli:command",
                 "Dual-robot base calibration from three-point wire-sensor measurements."),
    "plan": ("cobot_calib.apps.aubo.cli:command",
             "AUBO-i5 straight-line Cartesian planning vs OMPL RRTConnect."),
    "compensate": ("cobot_calib.apps.compensate.cli:command",
                   "Joints with which the calibrated robot reaches Cartesian targets, or a corrected joint program."),
    "design": ("cobot_calib.apps.design.cli:command",
               "D-optimal configurations for a mocap or socket session, as an executable joint trajectory."),
}


class LazyGroup(click.Group):
    def list_commands(self, ctx):
        return sorted(COMMANDS)

    def get_command(self, ctx, name):
        if name not in COMMANDS:
            return None
        target, _ = COMMANDS[name]
        module, attr = target.split(":")
        try:
            return getattr(importlib.import_module(module), attr)
        except (ImportError, AttributeError) as exc:
            help_text, reason = COMMANDS[name][1], str(exc)   # `exc` is unbound after the block

            @click.command(name=name, help=f"{help_text} [unavailable: {reason}]")
            def _unavailable():
                raise click.ClickException(f"command '{name}' is not available: {reason}")
            return _unavailable

    def format_commands(self, ctx, formatter):
        rows = [(name, COMMANDS[name][1]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(package_name="cobot-calib-pipeline")
@click.option("--project", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Project folder (configs/, raw/, processed/, reports/). Default: the nearest folder "
                   "at or above the working directory holding configs/ or a pipeline.yaml "
                   "($PIPELINE_PROJECT if set).")
@click.option("-v", "--verbose", count=True,
              help="More output: why each task runs, tracebacks of failures (every command).")
@click.option("-q", "--quiet", is_flag=True, help="No progress output, only errors and results (every command).")
def cli(project, verbose, quiet):
    """Kinematic calibration pipeline for collaborative robots.

    Typical use: `make all` in a checkout, or `pipeline init DIR` for a lab's own project; then
    read reports/summary.md. Every command has --help.

    Progress: a live display on a terminal, plain lines otherwise; NO_COLOR=1 turns colours off.
    Shell completion (bash): eval "$(_PIPELINE_COMPLETE=bash_source pipeline)" (zsh_source,
    fish_source for the other shells).
    """
    from cobot_calib.dag.progress import NORMAL, QUIET, VERBOSE, set_verbosity

    set_verbosity(QUIET if quiet else VERBOSE if verbose else NORMAL)
    if project is not None:
        from cobot_calib.catalog import use_project

        use_project(project)


def main(argv=None):
    """Console-script entry point; maps our input errors to exit code 2."""
    from threadpoolctl import threadpool_limits

    from cobot_calib.errors import InputError

    # One BLAS thread per process: our matrices are small and parallelism comes from dask;
    # multi-threaded OpenBLAS on small problems is up to 100× slower on 2 cores.
    threadpool_limits(1)
    try:
        code = cli.main(args=argv, standalone_mode=False)   # ctx.exit(n) returns n here
        if isinstance(code, int) and code:
            sys.exit(code)
    except InputError as exc:
        from cobot_calib.dag.progress import VERBOSE, verbosity

        if verbosity() >= VERBOSE:
            import traceback
            traceback.print_exc()
        click.echo(f"error: {exc}", err=True)
        sys.exit(2)
    except click.exceptions.Abort:
        click.echo("aborted", err=True)
        sys.exit(1)
    except click.ClickException as exc:
        exc.show()
        sys.exit(2 if isinstance(exc, click.UsageError) or exc.exit_code in (1, 2) else exc.exit_code)
    except click.exceptions.Exit as exc:
        sys.exit(exc.exit_code)
    sys.exit(0)
