"""The ``crossdomain`` command: one subcommand per job.

Subcommands live in their own modules and are imported when they run, so ``crossdomain --help``
stays fast. This is the only place that turns the toolkit's errors into one line on stderr and
exit code 2.
"""

from __future__ import annotations

import importlib
import re
import sys
from typing import Sequence

import click

from crossdomain import __version__

# subcommand name -> (module, attribute, one-line help shown by --help)
SUBCOMMANDS: dict[str, tuple[str, str, str]] = {
    "info": ("crossdomain.cli.info", "info", "Point count, fields, bounds and CRS of a cloud file."),
    "train": ("crossdomain.cli.train", "train", "Fine-tune a torchvision segmentation model on photos + masks."),
    "calibrate": ("calibration.cli", "calibrate", "Camera intrinsics from checkerboard or ChArUco photos."),
    "rig": ("calibration.cli", "rig", "Rig files (images, cameras, poses) from COLMAP or scanner mounts."),
    "demo": ("crossdomain.cli.demo", "demo", "The bridge workflow end to end on a built-in synthetic bridge."),
    "transfer": ("crossdomain.cli.transfer", "transfer", "Label a cloud from segmented photos by multi-view voting."),
    "prelabel-rgbd": ("crossdomain.cli.prelabel", "prelabel", "Pre-label every frame of an RGB-D dataset with GPCP."),
    "incremental": ("crossdomain.cli.incremental", "incremental", "Object instances scan by scan over registered, labelled scans."),
    "report": ("crossdomain.cli.report", "report", "One HTML page for a run: 3D viewer, scores, pictures."),
    "lanes": ("crossdomain.cli.lanes", "lanes", "Lane markings of a road cloud from its lidar intensity."),
    "train3d": ("crossdomain.cli.learn3d", "train3d", "Train the 3D point network (DGPointNet) on labelled clouds."),
    "predict3d": ("crossdomain.cli.learn3d", "predict3d", "Label every point of a cloud with a trained 3D point network."),
}


class LazyGroup(click.Group):
    """A click group that imports a subcommand's module only when that subcommand runs."""

    def list_commands(self, ctx: click.Context) -> list[str]:
        return sorted(SUBCOMMANDS)

    def get_command(self, ctx: click.Context, name: str) -> click.Command | None:
        if name not in SUBCOMMANDS:
            return None
        module, attr, _ = SUBCOMMANDS[name]
        return getattr(importlib.import_module(module), attr)

    def format_commands(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        rows = [(name, SUBCOMMANDS[name][2]) for name in self.list_commands(ctx)]
        with formatter.section("Commands"):
            formatter.write_dl(rows)


@click.group(cls=LazyGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="crossdomain")
def app() -> None:
    """Label 3D point clouds from 2D images (camera models, z-buffer, multi-view voting)."""


#: Python parameter names in library messages -> the option that sets them, where the names differ
#: (an underscore name ``a_b`` of an option ``--a-b`` is translated without being listed).
PYTHON_NAMES = {"class_map": "classes", "columns=": "columns"}


def in_cli_terms(message: str, argv: Sequence[str]) -> str:
    """``message`` with the Python parameter names of the invoked command's options replaced by
    their flags (``min_agreement`` -> ``--min-agreement``, ``class_map`` -> ``--classes``).

    Examples
    --------
    >>> in_cli_terms("min_agreement: expected a value in [0, 1]; or pass class_map", ["transfer", "--cloud", "a.las"])
    '--min-agreement: expected a value in [0, 1]; or pass --classes'
    >>> in_cli_terms("data/class_map.json: no such file", ["transfer"])
    'data/class_map.json: no such file'
    """
    command: click.Command = app
    ctx = click.Context(app)
    for token in argv:
        if not isinstance(command, click.Group):
            break
        sub = command.get_command(ctx, token) if not token.startswith("-") else None
        if sub is None:
            break
        command = sub
    flags = {p.name: next((o for o in p.opts if o.startswith("--")), p.opts[0])
             for p in command.params if isinstance(p, click.Option) and p.name}
    for python_name, option in [*PYTHON_NAMES.items(), *((n, n) for n in flags if "_" in n)]:
        if option in flags:
            # a whole word, not part of a path or file name (data/class_map.json stays as it is)
            message = re.sub(rf"(?<![\w\-/\\.]){re.escape(python_name)}(?![\w/\\]|\.\w)", flags[option], message)
    return message


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the exit code (2 for bad input, with one line on stderr)."""
    from crossdomain.core.errors import CrossdomainError
    args = sys.argv[1:] if argv is None else list(argv)
    try:
        app.main(args=args, prog_name="crossdomain", standalone_mode=False)
    except click.exceptions.Abort:
        print("crossdomain: aborted", file=sys.stderr)
        return 130
    except click.ClickException as exc:  # usage errors: click's own one-line message
        print(f"crossdomain: error: {exc.format_message()}", file=sys.stderr)
        return exc.exit_code if exc.exit_code else 2
    except (CrossdomainError, ValueError, FileNotFoundError, IsADirectoryError, NotADirectoryError,
            PermissionError) as exc:
        text = str(exc)
        if isinstance(exc, OSError) and exc.strerror and exc.filename is not None:   # not "[Errno 2] ..."
            text = f"{exc.filename}: {exc.strerror[:1].lower()}{exc.strerror[1:]}"
        message = "; ".join(line.strip() for line in text.strip().splitlines() if line.strip())
        print(f"crossdomain: error: {in_cli_terms(message, args)}", file=sys.stderr)
        return 2
    except click.exceptions.Exit as exc:
        return exc.exit_code
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
