"""Thread caps for the models that run inside a planner step.

A planner step runs small matrix products (a Social-GAN forward pass, a policy network). With
the libraries' default pools (torch's intra-op threads, OpenBLAS's threads behind numpy) a
product of a few hundred rows is split over every core, and on a machine whose cores are busy
(benchmark workers, the simulator) a step then waits for a preempted helper thread: a
(300, 32) x (32, 128) float32 product took 1.1 ms with two OpenBLAS threads on the loaded
2-core machine and 0.06 ms with one. :class:`ThreadLimit` caps both pools while a model runs
and restores them afterwards; the cap is a setting of the stage (``num_threads``, default 1),
never an import-time global.
"""

from __future__ import annotations

from types import TracebackType
from typing import Any

__all__ = ["ThreadLimit"]


class ThreadLimit:
    """``with limit:`` runs the body with torch and the BLAS libraries on ``num_threads``.

    Parameters
    ----------
    num_threads : threads inside the block (>= 1); None leaves the pools as they are.
    torch_threads : cap torch's intra-op pool (``torch.set_num_threads``).
    blas : cap the BLAS libraries numpy and scipy use (OpenBLAS, MKL, BLIS: found once, at
        construction, with ``threadpoolctl``).

    The previous counts are restored on exit; a pool already at ``num_threads`` is not touched.
    Not re-entrant (one planner step at a time).
    """

    def __init__(
        self, num_threads: int | None = 1, *, torch_threads: bool = True, blas: bool = True
    ) -> None:
        if num_threads is not None and int(num_threads) < 1:
            raise ValueError(f"num_threads must be >= 1 or None, got {num_threads}")
        self.num_threads = None if num_threads is None else int(num_threads)
        self._torch = torch_threads and self.num_threads is not None
        self._blas: list[Any] = []
        if blas and self.num_threads is not None:
            from threadpoolctl import ThreadpoolController

            self._blas = list(ThreadpoolController().select(user_api="blas").lib_controllers)
        self._restore: list[tuple[Any, int]] = []
        self._restore_torch: int | None = None

    def __enter__(self) -> ThreadLimit:
        n = self.num_threads
        if n is None:
            return self
        if self._torch:
            import torch

            old = torch.get_num_threads()
            if old != n:
                torch.set_num_threads(n)
                self._restore_torch = old
        for lib in self._blas:
            old = lib.get_num_threads()
            if old is not None and old != n:
                lib.set_num_threads(n)
                self._restore.append((lib, old))
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        if self._restore_torch is not None:
            import torch

            torch.set_num_threads(self._restore_torch)
            self._restore_torch = None
        for lib, old in self._restore:
            lib.set_num_threads(old)
        self._restore.clear()
