"""Progress bars (tqdm) that degrade to nothing when disabled or not installed."""

from __future__ import annotations

import contextlib

__all__ = ["bar"]


class _Null:
    def update(self, n=1):
        pass

    def set_postfix_str(self, s):
        pass


@contextlib.contextmanager
def bar(total: int, desc: str, disable: bool = False):
    if disable:
        yield _Null()
        return
    try:
        from tqdm.auto import tqdm
    except ImportError:  # pragma: no cover
        yield _Null()
        return
    with tqdm(total=total, desc=desc, dynamic_ncols=True) as pb:
        yield pb
