"""The pool of point-sized arrays (ffdem/laws/pool.py).

Why these must hold: the pool hands an array out again while the Newton solve
runs, so it must never give out one that anything can still read (a response,
a history, a view); and a solve must give the same bits with the pool as with
fresh arrays, or a reused array was changed under its reader.
"""

import numpy as np

import ffdem
from ffdem.laws import pool as pool_module
from ffdem.laws.constitutive import History
from ffdem.laws.pool import ArrayPool


def test_an_array_is_reused_only_once_nothing_else_holds_it() -> None:
    """Held, viewed or kept in a history: a fresh array; dropped by all: the same memory."""
    pool = ArrayPool(size=4)
    a = pool.empty((10, 3))
    b = pool.empty((10, 3))
    assert a is not b  # a is still held
    addr = a.__array_interface__["data"][0]
    del a
    c = pool.empty((10, 3))
    assert c.__array_interface__["data"][0] == addr and pool.reused == 1
    view = c[:, 1:]  # a view refers to the array that owns the memory
    del c
    assert pool.empty((10, 3)).__array_interface__["data"][0] != addr
    del view
    h = History(failed=np.zeros(10, dtype=bool), plastic=pool.empty((10, 3)))
    held = h.plastic.__array_interface__["data"][0]
    assert all(pool.empty((10, 3)).__array_interface__["data"][0] != held for _ in range(3))
    # Another shape or dtype is another array.
    assert pool.empty((10,), bool).dtype == bool and pool.empty((10,), bool).shape == (10,)


def test_beyond_its_size_the_pool_hands_out_fresh_arrays() -> None:
    """Past ``size`` arrays held at once, new ones are given but not kept."""
    pool = ArrayPool(size=2)
    held = [pool.empty((4,)) for _ in range(5)]
    assert len({id(a) for a in held}) == 5
    assert len(pool._arrays[((4,), np.dtype(float).str)]) == 2


def test_newton_solve_gives_the_same_bits_with_fresh_arrays(monkeypatch) -> None:
    """The Mohr–Coulomb seed cube (points slide over several load steps, line searches,
    predicted and plain starts: many responses alive at once) solved with the pool and
    with a fresh array for every request: the displacements, states and iteration
    counts must be identical, so no reused array was written while still read."""
    from ffdem.validation.boussinesq import Case
    from ffdem.validation.nonlinear import seed_law, seed_scene

    def solve() -> ffdem.Result:
        case = Case(n=6, nu=0.3)
        s = ffdem.box_grid((6, 6, 6), case.h)
        m, el, _ = seed_scene(s, case)
        m.set_law(np.arange(s.contacts.n_contacts), seed_law(el, 30.0, 100.0))  # low cohesion
        return ffdem.solve(m, method="direct", steps=5, max_step=0.2)

    pools: list[ArrayPool] = []
    init = ArrayPool.__init__

    def recorded(self: ArrayPool, *args, **kwargs) -> None:
        init(self, *args, **kwargs)
        pools.append(self)

    with monkeypatch.context() as mp:
        mp.setattr(ArrayPool, "__init__", recorded)
        pooled = solve()
    assert sum(p.reused for p in pools) > 0  # arrays were handed out again
    monkeypatch.setattr(pool_module.ArrayPool, "empty", lambda self, shape, dtype=float:
                        np.empty(shape, dtype))  # fmt: skip
    fresh = solve()
    assert np.array_equal(pooled.displacement, fresh.displacement)
    assert np.array_equal(pooled.contact_state, fresh.contact_state)
    assert [h["iterations"] for h in pooled.history] == [h["iterations"] for h in fresh.history]
    assert np.any(pooled.contact_state == 1) and np.any(pooled.contact_state == 2)  # slid, opened
