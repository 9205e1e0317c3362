"""Progress bars for long work (benchmarks, replays): on stderr, and only when stderr is a terminal, so that
piped output and logs stay clean."""

from __future__ import annotations

import sys
from collections.abc import Iterable, Iterator
from typing import Any, TypeVar

T = TypeVar("T")


def quiet() -> bool:
    """No bars when stderr is not a terminal (a pipe, a file, CI)."""
    return not (hasattr(sys.stderr, "isatty") and sys.stderr.isatty())


def progress_bar(items: Iterable[T], *, enabled: bool = True, **kw: Any) -> Iterator[T]:
    """``items`` with a tqdm bar on stderr when ``enabled`` and stderr is a terminal; ``items`` as they are else."""
    if not enabled or quiet():
        yield from items
        return
    from tqdm import tqdm

    yield from tqdm(items, file=sys.stderr, leave=False, dynamic_ncols=True, **kw)


def bar(total: float, *, enabled: bool = True, **kw: Any) -> Any:
    """A manual bar (``update(n)``, ``close()``); a do-nothing one when quiet."""
    from tqdm import tqdm

    return tqdm(total=total, file=sys.stderr, leave=False, dynamic_ncols=True, disable=not enabled or quiet(), **kw)
