"""Atomic file writes: a reader sees the old file or the complete new one, never half.

Every writer of the package (HDF5 snapshots and initial conditions, ECSV gate
tables, JSON reports, Markdown results, PNG figures) writes to a temporary name
in the target's directory and renames it over the target when complete.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path


def _umask() -> int:
    """Return the process umask (reading it means setting it, so set it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it over ``path`` on success.

    The temporary file exists (empty) when the block starts, so that writers
    that open it by name may truncate it. When the block returns, the file gets
    the mode that ``open()`` gives a new file (``0o666 & ~umask``) and replaces
    ``path`` in one rename; when it raises, the temporary file is removed and
    ``path`` is left as it was.

    Parameters
    ----------
    path : str or os.PathLike
        The file to write.

    Yields
    ------
    Path
        The temporary file, ``.<name>.<random>.tmp`` in the same directory.

    Raises
    ------
    FileNotFoundError
        If the directory of ``path`` does not exist.
    """
    path = os.fspath(path)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(directory):
        raise FileNotFoundError(f"cannot write {path}: directory {directory} does not exist")
    fd, tmp = tempfile.mkstemp(dir=directory, prefix=f".{os.path.basename(path)}.", suffix=".tmp")
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(OSError):
            os.remove(tmp)
        raise


def write_text(path, text: str) -> Path:
    """Write ``text`` (UTF-8) to ``path`` atomically and return ``path`` as a `Path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text, encoding="utf-8")
    return Path(path)


def new_figure(**figure_kwargs):
    """Return a matplotlib figure drawn by the Agg canvas, without pyplot.

    A figure of its own (no pyplot state, nothing to close) and no GUI backend to
    import: about half a second less per process than ``plt.subplots``.

    Parameters
    ----------
    **figure_kwargs
        Passed to ``matplotlib.figure.Figure`` (``figsize``, ``layout``, ...).
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(**figure_kwargs)
    FigureCanvasAgg(fig)
    return fig


def save_figure(fig, path, **savefig_kwargs) -> Path:
    """Save a matplotlib figure to ``path`` atomically, in the format of its suffix.

    Parameters
    ----------
    fig : matplotlib.figure.Figure
        The figure.
    path : str or os.PathLike
        Output file; its suffix names the format (``.png`` if it has none).
    **savefig_kwargs
        Passed to ``Figure.savefig`` (``dpi``, ...).

    Returns
    -------
    Path
        The file written.
    """
    path = Path(path)
    with atomic_path(path) as tmp:
        fig.savefig(tmp, format=path.suffix[1:] or "png", **savefig_kwargs)
    return path
