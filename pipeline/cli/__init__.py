"""The command line: thin click commands that parse arguments and call library functions. Each
command lives in a module of this package (or of its app) and is imported lazily, so
``pipeline --help`` is instant and a broken optional module cannot break the others.

Exit codes: 0 success, 1 some work failed (others completed), 2 usage / input / config error.
"""
from __future__ import annotations

import importlib
import sys

import click

# name -> (module:attribute of a click.Command, one-line help shown by `pipeline --help`)
COMMANDS: dict[str, tuple[str, str]] = {
    "all": ("pipeline.cli.robots:all_command",
            "What `make all` runs: every stage that exists, on the default recordings."),
    "fk": ("pipeline.cli.robots:fk_command",
           "Forward kinematics of a robot at one configuration: print the tool pose."),
    "robots": ("pipeline.cli.robots:robots_command",
               "Validate every robot config and export the nominal models (YAML + URDF)."),
    "export": ("pipeline.cli.robots:export_command",
               "Export a robot config or model.yaml as model.yaml and model.urdf."),
    "run": ("pipeline.cli.run:run_command",
            "Run the calibration DAG (sessions → datasets → validations → reports), incrementally."),
    "check": ("pipeline.cli.check:check_command",
              "Check recordings (rates, visibility, sync, joint coverage) without identifying."),
    "evaluate": ("pipeline.cli.evaluate:evaluate_command",
                 "Score any model.yaml on any session or dataset and print the error table."),
    "simulate": ("pipeline.simulate.cli:command",
                 "Generate realistic raw recordings (Motive CSV + joint logs) with ground truth."),
    "dualbase": ("pipeline.apps.dualbase.cli:command",
                 "Dual-robot base calibration from three-point wire-sensor measurements."),
    "plan": ("pipeline.apps.aubo.cli:command",
             "AUBO-i5 straight-line Cartesian planning vs OMPL RRTConnect."),
    "compensate": ("pipeline.apps.compensate.cli:command",
                   "Joints with which the calibrated robot reaches Cartesian targets, or a corrected joint program."),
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
def cli():
    """Kinematic calibration pipeline for collaborative robots.

    Typical use: `make all`, then read reports/summary.md. Every command has --help.
    """


def main(argv=None):
    """Console-script entry point; maps our input errors to exit code 2."""
    from threadpoolctl import threadpool_limits

    from pipeline.errors import InputError

    # One BLAS thread per process: our matrices are small and parallelism comes from dask;
    # multi-threaded OpenBLAS on small problems is up to 100× slower on 2 cores.
    threadpool_limits(1)
    try:
        code = cli.main(args=argv, standalone_mode=False)   # ctx.exit(n) returns n here
        if isinstance(code, int) and code:
            sys.exit(code)
    except InputError as exc:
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
