"""Progress of an incremental Newton solve: one log line per converged step, and a bar.

Every converged load step is reported through the solving module's logger at
INFO: the step number, the load factor λ, the Newton iterations of the step
and its final unbalanced-force ratio ‖r‖ / ‖F‖ (the ratio the solve's ``tol``
bounds; docs/solving.md). With ``progress=True`` a tqdm bar also runs over λ
from its start to 1; tqdm is optional, and without it only the log reports.
"""

from __future__ import annotations

import logging
import sys
from typing import Any


def progress_bar(enabled: bool | None, start: float, desc: str = "newton") -> Any:
    """A tqdm bar over λ ∈ [start, 1], or None (not asked for, or no tqdm).

    ``enabled=None``: when stderr is a terminal, so that an interactive run
    shows its progress and tests, pipes and batch jobs stay quiet.
    """
    if enabled is None:
        enabled = bool(getattr(sys.stderr, "isatty", lambda: False)())
    if not enabled:
        return None
    try:
        from tqdm.auto import tqdm
    except ImportError:  # tqdm is optional; logging still reports progress
        return None
    return tqdm(total=1.0, initial=start, desc=desc, unit="λ", leave=False)


class StepProgress:
    """Reports converged Newton steps to a logger and, if enabled, to a tqdm bar.

    Parameters
    ----------
    logger : logging.Logger
        The logger of the solving module (INFO per converged step).
    enabled : bool
        Show a tqdm bar (``progress=True``).
    start : float
        Load factor the solve starts from (a resumed solve starts above 0).
    """

    def __init__(self, logger: logging.Logger, enabled: bool | None, start: float = 0.0) -> None:
        self.log = logger
        self.bar = progress_bar(enabled, start)

    def step(self, step_no: int, lam: float, record: dict[str, Any]) -> None:
        """One converged step; ``record`` is its history dict (``iterations``, ``residuals``)."""
        ratio = float(record["residuals"][-1]) if record.get("residuals") else float("nan")
        self.log.info(
            "step %d: λ = %.6g in %d iterations, unbalanced force ratio %.3e "
            "(%d slipping, %d open points)",
            step_no,
            lam,
            record["iterations"],
            ratio,
            record.get("n_slip", 0),
            record.get("n_open", 0),
        )
        if self.bar is not None:
            self.bar.n = min(lam, 1.0)
            self.bar.set_postfix(step=step_no, it=record["iterations"], ratio=f"{ratio:.1e}")

    def close(self) -> None:
        """Close the bar (called however the solve ends)."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None
