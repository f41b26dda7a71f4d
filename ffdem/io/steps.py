"""Keep the state of every load step of a Newton solve, through its ``callback``.

The Newton solve calls ``callback(record, dofs (N, 6), tau (Q, 3))`` after
every converged step (:mod:`ffdem.analyses.newton`). Those give the block
DOFs and the point tractions but not the point states, so
:class:`StepRecorder` replays the joint law along the same path: from the
committed history of the previous step it evaluates the law at the step's
DOFs, exactly as the solve does before it commits the step. The tractions it
gets back must equal the ones the solve passed (checked at every step, to
1e-9 of the largest): a replay that ever disagrees is a bug, and raises
instead of writing states that the solve did not have.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..analyses.common import finish, prepare
from ..analyses.result import Result
from ..assembly.joints import joint_response
from ..errors import InputError
from ..laws.constitutive import History, point_laws
from ..model import Model


class StepRecorder:
    """A Newton ``callback`` that keeps one :class:`~ffdem.Result` per converged step.

    Parameters
    ----------
    model : Model
        The model being solved (nonlinear joints: elastic models have one step).
    initial : Result, optional
        The ``initial=`` result of a staged solve; its point history and
        applied loads are the starting point, as in the solve.

    Notes
    -----
    A solve continued with ``resume=`` starts from a checkpoint's history the
    recorder does not see: the check at the first step then fails and raises
    ``RuntimeError`` instead of recording wrong states.

    Attributes
    ----------
    results : list of Result
        One per converged step, in order, with ``load_factor`` the step's λ,
        ``history`` the step's record, ``point_state`` and
        ``point_history`` as a full solve gives them.

    Examples
    --------
    >>> steps = StepRecorder(model)                         # doctest: +SKIP
    >>> ffdem.solve(model, steps=8, callback=steps)         # doctest: +SKIP
    >>> ffdem.write_pvd("pushover.pvd", model, steps.results)  # doctest: +SKIP
    """

    def __init__(self, model: Model, initial: Result | None = None) -> None:
        if not isinstance(model, Model):
            raise InputError(f"model must be an ffdem.Model, got {type(model).__name__}")
        self.model = model
        self.results: list[Result] = []
        self._setup = prepare(model)
        self._law = point_laws(model.laws, model.law_index, model.system)
        n_points = self._law.n_points
        self._history = History.initial(n_points)
        self._F0 = np.zeros((model.system.n_blocks, 6))
        if initial is not None:
            hist = initial.point_history if isinstance(initial, Result) else None
            if not isinstance(hist, History) or len(hist.failed) != n_points:
                raise InputError("initial must be the Result of a nonlinear solve of this model")
            self._history = hist
            self._F0 = np.asarray(initial.info["applied_loads"], dtype=float).reshape(-1, 6)

    def __call__(self, record: dict[str, Any], dofs: np.ndarray, tau: np.ndarray) -> None:
        system = self.model.system
        resp = joint_response(system, self._law, dofs, self._history)
        scale = max(float(np.abs(tau).max(initial=0.0)), 1e-300)
        if not np.allclose(resp.tau, tau, rtol=0, atol=1e-9 * scale):
            raise RuntimeError(
                f"StepRecorder: replaying the joint law at step {record.get('step')} does not "
                "reproduce the solve's tractions; the point states would be wrong"
            )
        self._history = resp.local.history
        lam = float(record["load_factor"])
        state = resp.local.state
        applied = self._F0 + lam * (self._setup.loads - self._F0)
        info = {"solver": "newton (recorded step)", "opening": resp.local.opening.copy()}
        self.results.append(
            finish(
                self._setup,
                np.asarray(dofs, dtype=float).reshape(-1, 6),
                tau,
                load_factor=lam,
                point_state=state.copy(),
                point_history=resp.local.history,
                converged=True,
                iterations=int(record.get("iterations", 0)),
                history=[dict(record)],
                info=info,
                applied_loads=applied,
            )
        )
