"""Sparse kernels of the implicit solver against dense linear algebra."""

import mmap
import sys

import numpy as np
import pytest
import scipy.sparse as sp

from conftest import crack_line
from demfat.linalg import (elimination_tree, sparse_triangular_solve,
                           supernodal_transpose_solve_at, supernodal_unit_lower_solve,
                           supernode_ends, unit_lower_transpose_solve_at)
from demfat.solvers.factor import SparseFactor, union_right_hand_sides
from demfat.solvers.implicit import ImplicitSolver


def _cholesky_pattern(rng, n, density):
    """The Cholesky factor T of a random sparse SPD matrix A (dense, zeros dropped) and the
    elimination tree of A."""
    a = sp.random(n, n, density=density, random_state=rng).toarray()
    a = sp.csc_matrix(a + a.T + n * np.eye(n))
    t = sp.csc_matrix(np.linalg.cholesky(a.toarray()))
    return t, elimination_tree(a.indptr, a.indices)


def test_sparse_triangular_solve_matches_dense():
    """X = T^-1 B for a random sparse lower-triangular T (a Cholesky pattern) and two
    right-hand sides on the same 3 rows: the solve restricted to the elimination-tree paths
    equals the dense solve, with or without a unit diagonal; scratch comes back clean."""
    rng = np.random.default_rng(1)
    n = 60
    t, parent = _cholesky_pattern(rng, n, 0.03)
    work, mark, stack = np.zeros((n, 2)), np.zeros(n, np.bool_), np.empty(n, np.int64)
    b_idx = np.array([5, 17, 40])
    b_val = np.array([[1.0, 0.3], [-2.0, 0.0], [0.5, -1.5]])
    b = np.zeros((n, 2))
    b[b_idx] = b_val
    for unit in (False, True):
        dense = t.toarray()
        if unit:
            np.fill_diagonal(dense, 1.0)
        idx, val = sparse_triangular_solve(t.indptr, t.indices, t.data, t.diagonal(), unit,
                                           parent, b_idx, b_val, work, mark, stack)
        x = np.zeros((n, 2))
        x[idx] = val
        np.testing.assert_allclose(x, np.linalg.solve(dense, b), rtol=1e-12, atol=1e-14)
        assert np.all(np.diff(idx) > 0) and idx[0] == 5 and len(idx) < n
        assert not work.any() and not mark.any()


def test_supernode_ends_are_the_fundamental_supernodes(plate_factory):
    """``supernode_ends`` of the cracked d = 4 mm plate's L: within a run, each column's
    parent is the next and its rows below the diagonal are the next column's rows; a run
    ends where that fails (fundamental supernodes, maximal); some runs are wide."""
    factor = ImplicitSolver.for_specimen(plate_factory(4e-3))._ref.k0
    indptr, indices, _ = factor._l
    ends, parent = factor.supernodes(), factor._parent
    n = len(ends)

    def joined(j):
        return (parent[j] == j + 1 and np.array_equal(indices[indptr[j] + 1:indptr[j + 1]],
                                                      indices[indptr[j + 1]:indptr[j + 2]]))

    for j in range(n - 1):
        assert ends[j] == (ends[j + 1] if joined(j) else j)
    assert ends[n - 1] == n - 1
    assert np.bincount(ends).max() >= 8


def test_supernodal_solve_is_the_column_solve_bit_for_bit(plate_factory):
    """``supernodal_unit_lower_solve`` gives the reach and the values of
    ``sparse_triangular_solve`` (unit) bit for bit on the cracked d = 4 mm plate's L, for 1 to
    8 contacts' vectors (2 to 16 right-hand sides) near the tips and far from them, and
    leaves its scratch clean."""
    sp_ = plate_factory(4e-3)
    ref = ImplicitSolver.for_specimen(sp_)._ref
    factor = ref.k0
    ends = factor.supernodes()
    assert ends is not None
    rng = np.random.default_rng(7)
    near = np.argsort(np.linalg.norm(sp_.packing.positions[sp_.packing.contacts[:, 0]]
                                     - sp_.packing.positions[sp_.packing.contacts[
                                         sp_.tips[0], 0]], axis=1))
    for ids in (near[:1], near[:3], near[:8], rng.choice(sp_.packing.n_contacts, 5, False)):
        rows, coef = union_right_hand_sides(ref.pairs(ids))
        start = factor._perm_r[rows]
        work = np.zeros((len(factor._work), coef.shape[1]))
        want = sparse_triangular_solve(*factor._l, factor._udiag, True, factor._parent,
                                       start, coef, work, factor._mark, factor._stack)
        got = supernodal_unit_lower_solve(*factor._l, ends, factor._parent, start, coef,
                                          work, factor._mark, factor._stack)
        assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
        assert not work.any() and not factor._mark.any()


def test_supernodal_back_substitution_is_the_column_one_bit_for_bit(plate_factory):
    """``supernodal_transpose_solve_at`` gives the entries, and leaves y and the known marks,
    of ``unit_lower_transpose_solve_at`` bit for bit on the cracked d = 4 mm plate's L, over
    three calls on one y (the later ones reusing the reach of the earlier, some of their
    supernodes known in part)."""
    factor = ImplicitSolver.for_specimen(plate_factory(4e-3))._ref.k0
    n = len(factor._work)
    rng = np.random.default_rng(5)
    y0 = rng.normal(size=n)
    calls = [np.asarray(t, np.int64) for t in (rng.choice(n, 3, False), [0, n // 2, n - 1],
                                                  rng.choice(n, 20, False))]
    runs = []
    for supernodal in (False, True):
        y, known = y0.copy(), np.zeros(n, np.bool_)
        got = []
        for targets in calls:
            if supernodal:
                got.append(supernodal_transpose_solve_at(*factor._l, factor.supernodes(),
                                                         factor._parent, y, known, targets,
                                                         factor._stack))
            else:
                got.append(unit_lower_transpose_solve_at(*factor._l, factor._parent, y, known,
                                                         targets, factor._stack))
        runs.append((got, y, known))
    (got_a, y_a, known_a), (got_b, y_b, known_b) = runs
    assert all(np.array_equal(a, b) for a, b in zip(got_a, got_b))
    assert np.array_equal(y_a, y_b) and np.array_equal(known_a, known_b)
    assert 0 < known_a.sum() < n


ROUTES = [("cholmod", True), ("superlu", True), ("superlu", False)]


@pytest.mark.parametrize("backend, symmetric", ROUTES)
def test_bilinear_forms_of_contact_vectors(plate_factory, monkeypatch, backend, symmetric):
    """u^T K0^-1 v from the sparse factors (W_u . V_v) equals the full solve, for contact
    vectors of the cracked d = 4 mm plate; the LDL^T route of either factorisation and
    SuperLU's U^T route."""
    sp_ = plate_factory(4e-3)
    monkeypatch.setattr(SparseFactor, "backend", backend)
    solver = ImplicitSolver.for_specimen(sp_)
    factor = solver._ref.k0
    assert isinstance(factor, SparseFactor) and factor._symmetric
    factor._symmetric = symmetric
    ids = np.array([sp_.tips[0], sp_.tips[1], 5, 900])
    vectors = []
    for c in ids:
        dofs, bn, bs = solver._ref.rows([c])
        keep = (bn[0] != 0) | (bs[0] != 0)
        pair = factor.split(dofs[0][keep], np.column_stack([bn[0][keep], bs[0][keep]]))
        for coef, vw in zip((bn[0], bs[0]), pair):
            dense = np.zeros(solver._ref.n)
            np.add.at(dense, dofs[0][keep], coef[keep])
            vectors.append((dense, vw))
    for du, (_, wu) in vectors:
        for dv, (vv, _) in vectors:
            exact = du @ factor.solve(dv)
            w_dense = np.zeros(solver._ref.n)
            w_dense[wu[0]] = wu[1]
            assert abs(w_dense[vv[0]] @ vv[1] - exact) <= 1e-12 * abs(exact) + 1e-24


def _direct_displacement(sp_, solver):
    """(n, 3) displacements (u_x, u_y, theta) of a direct sparse solve of K(D) f at the
    solver's damage, with its constraints: the reference the low-rank field is checked on."""
    import scipy.sparse.linalg as spla

    from demfat.contact import stiffness_triplets

    p = sp_.packing
    rows, cols, vals = stiffness_triplets(p.contacts, p.normals, p.arms, p.radii, sp_.kn,
                                          sp_.ks, solver.damage())
    n3 = 3 * p.n_particles
    k = sp.csc_matrix((vals, (rows, cols)), shape=(n3, n3))
    free = solver._ref.free
    x = np.zeros(n3)
    x[free] = spla.spsolve(k[free][:, free], solver._load[free])
    return (x * solver._scale).reshape(-1, 3)


@pytest.mark.parametrize("backend, symmetric", ROUTES)
def test_full_field_equals_direct_solve(plate_factory, monkeypatch, backend, symmetric):
    """After two commits (broken contacts in the base) and with two partly damaged tips
    active, the displacement field equals a direct sparse solve of K(D) f, through the
    half-solve from the sparse factors (symmetric pivoting) and through the full solve."""
    sp_ = plate_factory(4e-3)
    monkeypatch.setattr(SparseFactor, "backend", backend)
    solver = ImplicitSolver.for_specimen(sp_)
    assert solver._ref.k0.backend_used == backend
    solver._ref.k0._symmetric = symmetric
    line = np.array([crack_line(sp_, 0), crack_line(sp_, 1)])
    solver.set_damage(line[:, 3], 1.0)
    solver.commit()
    solver.set_damage(line[:, 4], 1.0)
    solver.commit()
    solver.set_damage(line[:, 5], [0.3, 0.6])
    got = solver.displacement()
    want = _direct_displacement(sp_, solver)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())
    # Any contacts other than the active tips: restricted back-substitution (symmetric) or
    # the full field, against the direct solve.
    from demfat.contact import contact_displacements

    p = sp_.packing
    ids = np.concatenate([line[:, 6], line[:, 1], np.arange(0, p.n_contacts, 37)])
    dn, ds = solver.contact_displacements(ids)
    dn0, ds0 = contact_displacements(want, p.contacts, p.normals, p.arms, ids)
    scale_d = np.abs(dn0).max()
    np.testing.assert_allclose(dn, dn0, rtol=0, atol=1e-9 * scale_d)
    np.testing.assert_allclose(ds, ds0, rtol=0, atol=1e-9 * scale_d)


def test_couplings_of_tips_that_go_on_across_commits(plate_factory):
    """P, the base-to-tip couplings of the active update, is kept per tip and only extended
    by the base columns added since (``Base.couplings``): with two tips partly damaged over
    three commits (each commit absorbs them into the base, and they go on), and a third tip
    joining, P equals the dots of every base W factor with the tips' V factors computed
    afresh, bit for bit, and the field equals a direct solve."""
    sp_ = plate_factory(4e-3)
    solver = ImplicitSolver.for_specimen(sp_)
    line = np.array([crack_line(sp_, 0), crack_line(sp_, 1)])
    tips = line[:, 3]
    for damage in ([0.2, 0.4], [0.5, 0.7], [0.6, 0.9]):
        solver.set_damage(tips, damage)
        solver.commit()
    solver.set_damage(tips, [0.7, 0.95])
    solver.set_damage(line[0, 4], 0.1)
    got = solver.displacement()
    active, base, ref = solver._active, solver._base, solver._ref
    assert len(base.ids) == 2 and len(active.ids) == 3
    fresh = np.empty_like(active.p)
    for j, v in enumerate(ref.vectors(active.ids.tolist())):
        fresh[:, j] = base.w_cols.dots(ref.k0.scatter(v))
        ref.k0.clear(v)
    assert np.array_equal(active.p, fresh)
    want = _direct_displacement(sp_, solver)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


def test_restricted_back_substitution_equals_full():
    """unit_lower_transpose_solve_at gives exactly the entries of the full L^-T y."""
    from demfat.linalg import unit_lower_transpose_solve, unit_lower_transpose_solve_at

    rng = np.random.default_rng(3)
    n = 300
    lower, parent = _cholesky_pattern(rng, n, 0.004)
    lower = (lower @ sp.diags(1.0 / lower.diagonal())).tocsc()  # unit diagonal
    dense = lower.toarray()
    y = rng.normal(size=n)
    full = y.copy()
    unit_lower_transpose_solve(lower.indptr, lower.indices, lower.data, full)
    np.testing.assert_allclose(full, np.linalg.solve(dense.T, y), rtol=1e-10, atol=1e-10)
    known, stack = np.zeros(n, np.bool_), np.empty(n, np.int64)
    y_work = y.copy()
    for targets in ([5, 77, 200, 299, 5], [76, 5, 0]):  # the second reuses the first's reach
        targets = np.array(targets, np.int64)
        got = unit_lower_transpose_solve_at(lower.indptr, lower.indices, lower.data, parent,
                                            y_work, known, targets, stack)
        np.testing.assert_allclose(got, full[targets], rtol=1e-13, atol=1e-13)
    assert known.sum() < n  # only the reach was computed
    np.testing.assert_allclose(y_work[known], full[known], rtol=1e-13, atol=1e-13)


def test_cholmod_factor_is_the_unit_ldlt_of_the_permuted_stiffness(plate_factory):
    """CHOLMOD's Cholesky rewritten as unit L and D (exact zeros dropped, int32 rows):
    P K0 P^T = L D L^T to round-off, and the full solve has a round-off residual. CHOLMOD is
    the default factorisation (cvxopt is a dependency)."""
    sp_ = plate_factory(4e-3)
    solver = ImplicitSolver.for_specimen(sp_)
    factor = solver._ref.k0
    assert factor.backend_used == "cholmod" and factor._symmetric
    indptr, indices, data = factor._l
    assert indices.dtype == np.int32 and np.all(data != 0.0)
    n = len(indptr) - 1
    lower = sp.csc_matrix((data, indices, indptr), shape=(n, n))
    assert np.all(lower.diagonal() == 1.0) and sp.triu(lower, 1).nnz == 0
    assert np.all(factor._parent[:-1] > np.arange(n - 1))  # one tree: only the last is a root
    # Every stored L_ij is on the elimination-tree path of j (what the restricted solves
    # rely on): climbing from j by parents meets each row i of column j in increasing order.
    parent = factor._parent
    for j in range(n):
        rows = np.sort(indices[indptr[j]:indptr[j + 1]])
        node = j
        for i in rows[rows > j]:
            while node < i:
                node = parent[node]
                assert node >= 0
            assert node == i
    p = sp_.packing
    from demfat.contact import stiffness_triplets

    rows, cols, vals = stiffness_triplets(p.contacts, p.normals, p.arms, p.radii, sp_.kn,
                                          sp_.ks, sp_.damage0)
    reduced = solver._ref.reduced
    rows, cols = reduced[rows], reduced[cols]
    keep = (rows < n) & (cols < n)
    k0 = sp.csr_matrix((vals[keep], (rows[keep], cols[keep])), shape=(n, n))
    order = np.argsort(factor._perm_r)  # factor row k is dof order[k]
    permuted = k0[order][:, order].toarray()
    ldlt = (lower @ sp.diags(factor._udiag) @ lower.T).toarray()
    np.testing.assert_allclose(ldlt, permuted, rtol=0, atol=1e-12 * np.abs(permuted).max())
    b = np.random.default_rng(0).normal(size=(n, 2))
    x = factor.solve(b)
    assert np.linalg.norm(k0 @ x - b) <= 1e-12 * np.linalg.norm(k0 @ np.abs(x))


def test_supernodes_read_in_place_equal_getfactor(plate_factory, monkeypatch):
    """The factor read from CHOLMOD's supernodes in place is the one cvxopt's getfactor
    copies out: same ordering, same L and D entry for entry."""
    from demfat.solvers import factor as factor_module

    sp_ = plate_factory(4e-3)
    in_place = ImplicitSolver.for_specimen(sp_)._ref.k0
    monkeypatch.setattr(factor_module, "_direct_factor", lambda k0, order: None)
    monkeypatch.setattr(factor_module, "_supernodes", lambda factor, n: None)
    copied = ImplicitSolver.for_specimen(sp_)._ref.k0
    assert np.array_equal(in_place._perm_r, copied._perm_r)
    for a, b in zip(in_place._l, copied._l):
        assert np.array_equal(a, b)
    assert np.array_equal(in_place._udiag, copied._udiag)


def _whole_pages(values, start):
    """The part of ``values[start:]`` that covers whole memory pages."""
    base, page = values.ctypes.data, mmap.PAGESIZE
    first = -(-(base + start * values.itemsize) // page) * page
    end = (base + values.nbytes) // page * page
    return values[(first - base) // values.itemsize:(end - base) // values.itemsize]


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="madvise MADV_DONTNEED")
def test_factor_padding_is_given_back_after_the_rewrite(plate_factory, monkeypatch):
    """Once CHOLMOD's supernodes are rewritten as L at the front of their value array, the
    whole pages behind L (padding, and entries already moved forward) go back to the system
    (they read as zeros), and L is the one of a factor that keeps them, bit for bit."""
    from demfat.solvers import factor as factor_module

    stiffness = _reduced_stiffness_of(ImplicitSolver.for_specimen(plate_factory(4e-3)))
    released = SparseFactor(stiffness)
    values = released._supernodes[4]
    released.prepare_restricted()
    tail = _whole_pages(values, len(released._l[2]))
    assert tail.nbytes >= mmap.PAGESIZE and not tail.any()
    monkeypatch.setattr(factor_module, "release_pages", lambda view, start: 0)
    kept = SparseFactor(stiffness)
    kept_values = kept._supernodes[4]
    kept.prepare_restricted()
    assert _whole_pages(kept_values, len(kept._l[2])).any()  # what is given back held data
    for a, b in zip(released._l, kept._l):
        assert np.array_equal(a, b)


def _factor_pair(k0, monkeypatch, order=None):
    """SparseFactor of k0 from CHOLMOD called directly, and through cvxopt."""
    from demfat.solvers import factor as factor_module
    from demfat.solvers.cholmod_lib import DirectFactor

    direct = SparseFactor(k0, order)
    assert isinstance(direct._cholmod, DirectFactor)
    with monkeypatch.context() as m:
        m.setattr(factor_module, "_direct_factor", lambda k0, order: None)
        through_cvxopt = SparseFactor(k0, order)
    assert not isinstance(through_cvxopt._cholmod, DirectFactor)
    return direct, through_cvxopt


@pytest.mark.parametrize("given_order", [False, True])
def test_direct_cholmod_is_cvxopts_bit_for_bit(plate_factory, monkeypatch, given_order):
    """CHOLMOD called directly (the interpreter lock released) computes what cvxopt's
    symbolic, numeric and solve compute: the same ordering, the same factor and the same
    first solve, bit for bit; with an order offered too (CHOLMOD keeps its own or the given
    one by the same rule)."""
    solver = ImplicitSolver.for_specimen(plate_factory(4e-3))
    k0 = solver._ref.k0
    stiffness = _reduced_stiffness_of(solver)
    order = np.random.default_rng(1).permutation(stiffness.shape[0]) if given_order else None
    direct, through_cvxopt = _factor_pair(stiffness, monkeypatch, order)
    b = np.random.default_rng(0).normal(size=(stiffness.shape[0], 2))
    assert np.array_equal(direct.solve(b), through_cvxopt.solve(b))  # on the supernodes
    assert np.array_equal(direct.solve(b[:, 0]), through_cvxopt.solve(b[:, 0]))
    assert np.array_equal(direct._perm_r, through_cvxopt._perm_r)
    for a, c in zip(direct._l, through_cvxopt._l):
        assert np.array_equal(a, c)
    assert np.array_equal(direct._udiag, through_cvxopt._udiag)
    if not given_order:
        assert np.array_equal(direct._perm_r, k0._perm_r)


def test_direct_cholmod_reports_what_is_not_positive_definite(plate_factory, monkeypatch,
                                                              capfd):
    """A stiffness that is not positive definite is refused by both routes with the same
    column, and CHOLMOD prints nothing."""
    from demfat.solvers import factor as factor_module

    k0 = _reduced_stiffness_of(ImplicitSolver.for_specimen(plate_factory(4e-3))).tolil()
    k0[7, 7] = -k0[7, 7]
    k0 = k0.tocsc()
    messages = []
    for route in (factor_module._direct_factor, lambda k0, order: None):
        monkeypatch.setattr(factor_module, "_direct_factor", route)
        with pytest.raises(RuntimeError, match="not positive definite") as err:
            SparseFactor(k0)
        messages.append(str(err.value))
    assert messages[0] == messages[1]
    assert capfd.readouterr() == ("", "")


def test_direct_cholmod_falls_back_to_cvxopt_on_an_unexpected_layout(plate_factory,
                                                                     monkeypatch):
    """Should CHOLMOD's Common not start with the fields and defaults of cholmod.h, the
    factorisation goes through cvxopt as before."""
    from demfat.solvers import cholmod_lib
    from demfat.solvers.cholmod_lib import DirectFactor

    monkeypatch.setitem(cholmod_lib.DEFAULTS, "maxrank", 4)
    factor = ImplicitSolver.for_specimen(plate_factory(4e-3))._ref.k0
    assert factor.backend_used == "cholmod" and not isinstance(factor._cholmod, DirectFactor)


def _reduced_stiffness_of(solver):
    """K0 of ``solver`` on its free dofs (CSC), assembled again."""
    from demfat.solvers.reference import _reduced_stiffness

    ref = solver._ref
    return _reduced_stiffness(ref.packing, ref.kn, ref.ks, ref.d0, ref.reduced, ref.n)


def test_nested_dissection_order_changes_nothing_but_the_factor(plate_factory, monkeypatch):
    """METIS's order offered to CHOLMOD (forced on the small plate) is a permutation of the
    particles and leaves the equilibrium as it was."""
    pytest.importorskip("pymetis")
    from demfat.solvers import factor as factor_module

    sp_ = plate_factory(4e-3)
    plain = ImplicitSolver.for_specimen(sp_)
    monkeypatch.setattr(factor_module, "DISSECTION_MIN", 0)
    order = factor_module.nested_dissection(sp_.packing.n_particles, sp_.packing.contacts)
    assert np.array_equal(np.sort(order), np.arange(sp_.packing.n_particles))
    dissected = ImplicitSolver.for_specimen(sp_)
    for solver in (plain, dissected):
        solver.set_damage(sp_.crack_lines[:, 3], 1.0)
        solver.commit()
    want = plain.displacement()
    np.testing.assert_allclose(dissected.displacement(), want, rtol=0,
                               atol=1e-12 * np.abs(want).max())


def test_reach_is_the_sorted_union_of_tree_paths():
    """reach: the nodes on the elimination-tree paths from the starts up to the root or to
    a node already marked, ascending (its own heapsort), each once; marks are set on them."""
    from demfat.linalg import reach

    rng = np.random.default_rng(4)
    n = 400
    parent = np.array([rng.integers(j + 1, n) for j in range(n - 1)] + [-1], np.int64)
    mark, found = np.zeros(n, np.bool_), np.empty(n, np.int32)
    premarked = rng.choice(n, 20, replace=False)
    mark[premarked] = True
    starts = rng.choice(n, 30)
    want = set()
    for j in starts:
        while j >= 0 and j not in premarked:
            want.add(int(j))
            j = parent[j]
    got = reach(parent, starts, mark, found)
    assert got.tolist() == sorted(want)
    assert mark.sum() == len(want) + len(premarked)


@pytest.mark.parametrize("backend, symmetric", ROUTES)
def test_batched_split_is_each_contacts_own_bit_for_bit(plate_factory, monkeypatch, backend,
                                                        symmetric):
    """``split_many`` of several contacts (two sharing a particle, two far apart) in one
    solve gives each contact the reach and the values ``split`` gives it alone, bit for bit,
    on every route of the factorisation; the scratch arrays come back clean."""
    sp_ = plate_factory(4e-3)
    monkeypatch.setattr(SparseFactor, "backend", backend)
    solver = ImplicitSolver.for_specimen(sp_)
    ref, factor = solver._ref, solver._ref.k0
    factor._symmetric = symmetric
    p, q = sp_.packing.contacts[sp_.tips[0]]
    shared = np.flatnonzero((sp_.packing.contacts == p).any(1))[:2]
    pairs = ref.pairs([*shared.tolist(), int(sp_.tips[1]), 5, 900])
    together = factor.split_many(pairs)
    for pair, got in zip(pairs, together):
        alone = factor.split(*pair)
        for (va, wa), (vb, wb) in zip(alone, got):
            for x, y in ((va, vb), (wa, wb)):
                assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1])
    assert not factor._mark.any() and not factor._work.any()
    assert not factor._scratch[0]._kept.any()


def test_two_halves_on_two_threads_are_the_one_solve_bit_for_bit(plate_factory, monkeypatch):
    """``split_many`` in two halves on two threads (``SPLIT_MIN`` lowered to the small plate)
    gives every contact the reach and values of one solve of all, in the contacts' order,
    and leaves both threads' scratch clean; the couplings' dots in two halves equal those in
    one, bit for bit."""
    from demfat.solvers import factor as factor_module
    from demfat.solvers import low_rank

    sp_ = plate_factory(4e-3)
    solver = ImplicitSolver.for_specimen(sp_)
    ref, factor = solver._ref, solver._ref.k0
    ids = [int(sp_.tips[1]), *np.flatnonzero((sp_.packing.contacts == sp_.packing.contacts[
        sp_.tips[0], 0]).any(1))[:3].tolist(), 5, 900, int(sp_.tips[0])]
    pairs = ref.pairs(ids)
    one = factor.split_many(pairs)
    assert factor._scratch[1] is None  # below SPLIT_MIN: one solve
    monkeypatch.setattr(factor_module, "SPLIT_MIN", 0)
    monkeypatch.setattr(factor_module, "TWO_CORES", True)
    halves = factor.split_many(pairs)
    assert factor._scratch[1] is not None
    for a, b in zip(one, halves):
        for (va, wa), (vb, wb) in zip(a, b):
            for x, y in ((va, vb), (wa, wb)):
                assert np.array_equal(x[0], y[0]) and np.array_equal(x[1], y[1])
    for scratch in factor._scratch:
        assert not scratch.mark.any() and not scratch._kept.any()
    columns = low_rank.SparseColumns()
    columns.extend([w for pair in halves for _, w in pair])
    dense = np.random.default_rng(2).normal(size=(len(factor._work), 3))
    whole = columns.dots_many(dense, 1)
    monkeypatch.setattr(low_rank, "DOTS_SPLIT", 0)
    monkeypatch.setattr(low_rank, "TWO_CORES", True)
    assert np.array_equal(columns.dots_many(dense, 1), whole) and whole.shape == (13, 3)


def _fresh_couplings(base, ref, c):
    """Contact c's rows of P computed afresh: every base W factor dotted with its V factors."""
    fresh = np.empty((2 * len(base.ids), 2))
    for j, v in enumerate(ref.factors(c)[:2]):
        fresh[:, j] = base.w_cols.dots(ref.k0.scatter(v))
        ref.k0.clear(v)
    return fresh


def test_couplings_of_recent_candidates_are_kept_across_commits(plate_factory, monkeypatch):
    """The P rows of contacts weighed before a commit (not active) are kept across it, up to
    ``FACTORS_KEPT`` contacts, the least recently used dropped: weighed again with new ones,
    only the base columns added since are dotted for them, in batches of one start each, and
    every contact's rows equal the dots of every base W factor with its V factors computed
    afresh, bit for bit."""
    from demfat.solvers import low_rank

    monkeypatch.setattr(low_rank, "FACTORS_KEPT", 4)
    sp_ = plate_factory(4e-3)
    solver = ImplicitSolver.for_specimen(sp_)
    line = np.array([crack_line(sp_, 0), crack_line(sp_, 1)])
    base, ref = solver._base, solver._ref
    solver.set_damage(line[:, 3], [0.3, 0.6])
    solver.commit()
    seen = [int(c) for c in (line[0, 6], line[1, 6], 5, 900, 7)]
    base.couplings(seen)
    base.couplings(seen[1:])  # contact seen[0] the least recently used
    solver.set_damage(line[:, 4], [0.2, 0.5])
    solver.commit()  # active: line[:, 4]; kept besides them: the 2 most recent of seen
    assert set(base._coupling) == {*line[:, 4].tolist(), 900, 7}
    starts = []
    dots_many = low_rank.SparseColumns.dots_many
    monkeypatch.setattr(low_rank.SparseColumns, "dots_many",
                        lambda self, dense, start=0: starts.append((start, dense.shape[1]))
                        or dots_many(self, dense, start))
    contacts = [900, 11, 7, seen[0], 13, int(line[0, 8]), int(line[1, 9]), 17, 5]
    got = base.couplings(contacts)
    assert sorted(starts) == [(0, 14), (4, 4)]  # the seven new from 0, the two kept from 4
    for c, rows in zip(contacts, got):
        assert np.array_equal(rows, _fresh_couplings(base, ref, c))


def test_tip_displacements_from_the_capacitance_system_equal_the_field(plate_factory,
                                                                       monkeypatch):
    """After a commit, with one of four tips changed, ``tip_displacements`` makes all four
    the active set (three at their committed damage, w = 0) and gives their openings as the
    back-substitution of a second solver does, to round-off (measured 3.2e-16 of the largest);
    the energies of a next-tip search stay available."""
    sp_ = plate_factory(4e-3)
    line = np.array([crack_line(sp_, 0), crack_line(sp_, 1)])
    tips = np.array([line[0, 3], line[1, 3], line[0, 5], line[1, 5]])
    solvers = [ImplicitSolver.for_specimen(sp_) for _ in range(2)]
    for solver in solvers:
        solver.set_damage(tips, [0.3, 0.6, 0.0, 0.0])
        solver.commit()
        solver.set_damage(tips[2:3], 0.2)
    solvers[0].contact_displacements(tips)  # through the field, one tip active

    def no_back_substitution(*args):
        raise AssertionError("tip_displacements went through the field")

    monkeypatch.setattr(solvers[0]._field, "at", no_back_substitution)
    got = solvers[0].tip_displacements(tips)
    assert list(solvers[0]._active.contacts) == tips.tolist()
    dofs, bn, bs = solvers[1]._ref.rows(tips)
    x = solvers[1]._field.at(dofs.ravel(), solvers[1]._d).reshape(dofs.shape)
    want = (bn * x).sum(1), (bs * x).sum(1)
    scale = np.abs(want[0]).max()
    for g, w in zip(got, want):
        np.testing.assert_allclose(g, w, rtol=0, atol=9.5e-16 * scale)
    monkeypatch.undo()
    solvers[0].set_damage(tips[2:3], 0.0)
    assert np.isfinite(solvers[0].break_energy(line[0, 8:10])).all()


def test_permuted_elimination_tree_is_that_of_the_permuted_matrix():
    """``permuted_elimination_tree`` of A with an order equals ``elimination_tree`` of
    P A P^T formed explicitly, node for node."""
    from demfat.linalg import permuted_elimination_tree

    rng = np.random.default_rng(5)
    n = 300
    a = sp.random(n, n, density=0.02, random_state=rng, format="csc")
    a = (a + a.T + sp.identity(n)).tocsc()
    order = rng.permutation(n)
    position = np.empty(n, np.int64)
    position[order] = np.arange(n)
    permuted = a[order][:, order].tocsc()
    want = elimination_tree(permuted.indptr, permuted.indices)
    got = permuted_elimination_tree(a.indptr, a.indices, order.astype(np.int64), position)
    assert np.array_equal(got, want) and (got >= 0).sum() > n // 2
