"""``dsguide lasa``: the LASA handwriting benchmark."""

from __future__ import annotations

from .._progress import Progress
from .._threads import single_blas_thread
from ..bench.lasa import METHODS, SHAPES, lasa_directory, run_benchmark
from ..errors import UserError
from ..io import check_writable_dir
from ._common import JobResult, _use_agg


def lasa(out, *, shapes=None, methods=None, resume: bool = False, progress: Progress | None = None) -> JobResult:
    """The LASA handwriting benchmark (``docs/lasa.md``); results per shape are kept, so a run can resume.

    Parameters
    ----------
    out : str or Path
        Output folder.
    shapes, methods : list of str, optional
        Default: every single-pattern shape and every method.
    resume : bool
        Keep the shapes already finished in ``out``.
    progress : Progress, optional
        Stages and counts on stderr (default: silent).
    """
    _use_agg()
    lasa_directory()  # a clear message when the extra is missing
    shapes = list(shapes) if shapes else list(SHAPES)
    methods = list(methods) if methods else list(METHODS)
    unknown = [m for m in methods if m not in METHODS]
    if unknown:
        raise UserError(f"unknown method(s) {unknown}; expected some of {list(METHODS)}")
    bad = [s for s in shapes if s not in SHAPES]
    if bad:
        raise UserError(f"unknown shape(s) {bad}; expected some of {list(SHAPES)}")
    out = check_writable_dir(out)
    progress = progress or Progress(0, quiet=True)
    progress.total = 1
    with progress.stage(f"{len(shapes)} shapes x {len(methods)} methods"), single_blas_thread():
        results = run_benchmark(
            shapes, methods, out, resume=resume, progress=lambda k, n, shape: progress.update(k, n, f"shapes ({shape})")
        )
    table = (out / "results.md").read_text()
    return JobResult([out / "results.md", out / "results.json"], [], {"results": results, "table": table})
