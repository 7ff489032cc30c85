"""DAG-time helpers of the fluidrec Snakemake workflow.

The Snakefile asks fluidrec itself what a run needs: `fluidrec reconstruct INPUT
--plan [flags]` writes nothing and prints one JSON object (frames, video_frames,
cols, rows, memory_bytes, threads). From it come

* each job's `threads` and `mem_mb` (see `mem_mb` below for the margin), and
* the chunks of a long video (`chunk_ranges`), from `video_frames`.

Nothing here schedules anything: Snakemake does, locally or through its Slurm
executor plugin. Plans are cached per process, so a DAG with many jobs of one
video runs `--plan` once per distinct command line.
"""

from __future__ import annotations

import functools
import json
import math
import shlex
import subprocess
from typing import Sequence

# Flags the workflow sets itself; a video's `flags` must not carry them.
WORKFLOW_FLAGS = ("--out", "--force", "--plan", "--threads", "--overlap", "--quiet")
# ... and, for a chunked video, the frame range is the workflow's too.
CHUNK_FLAGS = ("--frames",)


# mem_mb = ceil(memory_bytes × MARGIN / MiB) + BASE_MB (config: memory_margin,
# memory_base_mb). The base covers what runs beside fluidrec in a job: on Slurm
# two Snakemake processes (the batch step's and the srun step's, ~150 MiB each
# as .ci/workflow measures them), the job's shell, and the ffmpeg decoding a
# video file.
DEFAULT_MEMORY_MARGIN = 1.25
DEFAULT_MEMORY_BASE_MB = 512


class PlanError(Exception):
    """fluidrec could not plan a run (bad input, bad flags, old binary)."""


def as_flags(value) -> list[str]:
    """Config flags as a list: a YAML list, or one string split like a shell would."""
    if value is None:
        return []
    if isinstance(value, str):
        return shlex.split(value)
    if isinstance(value, (list, tuple)):
        return [str(v) for v in value]
    raise ValueError(f"flags must be a list or a string, not {value!r}")


def check_flags(name: str, flags: Sequence[str], chunked: bool) -> None:
    """Refuse flags that would fight the workflow's own."""
    owned = WORKFLOW_FLAGS + (CHUNK_FLAGS if chunked else ())
    for flag in flags:
        key = flag.split("=", 1)[0]
        if key in owned:
            raise ValueError(
                f"video {name!r}: the workflow sets {key} itself; "
                f"remove it from the video's flags"
                + (" (a chunked video's frame range comes from `chunk`)" if key == "--frames" else "")
            )


@functools.lru_cache(maxsize=None)
def _run_plan(cmd: tuple[str, ...]) -> dict:
    try:
        proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    except FileNotFoundError as err:
        raise PlanError(f"cannot run fluidrec ({cmd[0]}): {err}") from None
    if proc.returncode != 0:
        raise PlanError(
            f"`{shlex.join(cmd)}` failed (exit {proc.returncode}):\n{proc.stderr.strip()}"
        )
    # ONE JSON object on stdout; tolerate blank lines around it.
    text = proc.stdout.strip()
    try:
        plan = json.loads(text)
    except json.JSONDecodeError as err:
        raise PlanError(f"`{shlex.join(cmd)}` printed no single JSON object ({err}):\n{text[:2000]}") from None
    for key in ("frames", "video_frames", "memory_bytes", "threads"):
        if key not in plan:
            raise PlanError(f"`{shlex.join(cmd)}`: the plan has no {key!r}: {plan}")
    return plan


def plan(command: Sequence[str]) -> dict:
    """The plan of one reconstruct command line (without --plan; it is added here)."""
    return _run_plan(tuple(command) + ("--plan",))


def stride_of(flags: Sequence[str]) -> int:
    """The --stride a reconstruct command line runs with: its flag, else its
    --config TOML file's `stride` (flags win, as in fluidrec), else 1."""
    stride = config_file = None
    for i, flag in enumerate(flags):
        key, eq, value = flag.partition("=")
        if key in ("--stride", "--config"):
            value = value if eq else (flags[i + 1] if i + 1 < len(flags) else None)
            if value is None:
                raise ValueError(f"{key} without a value")
            if key == "--stride":
                stride = value
            else:
                config_file = value
    if stride is None and config_file is not None:
        import tomllib

        with open(config_file, "rb") as f:
            stride = tomllib.load(f).get("stride")
    return int(stride) if stride is not None else 1


def chunk_ranges(video_frames: int, chunk: int) -> list[tuple[int, int]]:
    """Split frames 0..video_frames into ceil(n / chunk) contiguous ranges [a, b).

    The ranges are as equal as integers allow (none longer than `chunk`), so a
    61-frame video in chunks of 20 becomes 15+15+15+16 rather than 20+20+20+1:
    a one-frame chunk would pay the whole settle and overlap for one frame.
    """
    if chunk <= 0:
        raise ValueError(f"chunk must be a positive number of frames, not {chunk}")
    if video_frames <= 0:
        raise ValueError("the video has no frames")
    count = math.ceil(video_frames / chunk)
    bounds = [(i * video_frames) // count for i in range(count + 1)]
    return [(bounds[i], bounds[i + 1]) for i in range(count)]


def mem_mb(memory_bytes: int, margin: float, base_mb: int) -> int:
    """Memory to request: fluidrec's estimate × margin + a fixed base, in MiB.

    The estimate covers fluidrec's own large buffers (shape from shading's frames,
    the fluid's particles); the base what runs beside it (DEFAULT_MEMORY_BASE_MB).
    """
    return int(math.ceil(memory_bytes * margin / 2**20)) + int(base_mb)
