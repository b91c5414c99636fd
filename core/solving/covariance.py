"""Marginal covariances of a bundle adjustment without inverting its normal matrix.

The covariance of the refined parameters is ``sigma^2 (J^T J)^-1``; the user
needs only small diagonal blocks of it (each body's intrinsics, each shape's
form, each photo's centre). Photos never share a row of J, so their blocks of
``A = J^T J`` are independent: eliminating them (the Schur complement, as in
the reduced camera system of bundle adjustment) leaves a small dense system
for everything else. Its inverse holds the bodies' and shapes' covariances,
and each photo's own block follows in a few small products. The same
factorisation tells whether A is singular (some unknown not determined).

A is Jacobi-scaled first (unit diagonal), so "singular" means the same as a
tiny singular value of the column-scaled Jacobian.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg
import scipy.linalg.lapack
import scipy.sparse

#: reciprocal condition number of the scaled normal matrix below which it is singular
#: (a singular value ratio of 1e-8 of the column-scaled Jacobian).
RCOND_SINGULAR = 1e-16


class SingularNormalMatrix(np.linalg.LinAlgError):
    """J^T J is singular: some parameter is not determined by the marks."""

    def __init__(self, null_vector: np.ndarray):
        super().__init__("the normal matrix is singular")
        self.null_vector = null_vector


class MarginalCovariance:
    """Factorisation of A for queries of diagonal blocks of inv(A).

    Args:
        A: symmetric positive semi-definite n x n (sparse or dense).
        eliminate: disjoint index blocks with no coupling between them in A
            (the six parameters of each photo).
        dense_limit: below this size inv(A) is formed directly (default DENSE_LIMIT; lines, whose
            parameters are blocks of one, eliminate cheaply from fewer).
    Raises:
        SingularNormalMatrix, with an approximate null vector, when A is singular.
    """

    DENSE_LIMIT = 300  # parameters; below this inv(A) is formed directly

    def __init__(self, A, eliminate: list[np.ndarray], dense_limit: int | None = None):
        n = A.shape[0]
        self.n = n
        if n <= (self.DENSE_LIMIT if dense_limit is None else dense_limit):
            self._init_dense(A.toarray() if scipy.sparse.issparse(A) else np.asarray(A))
            return
        A = scipy.sparse.csr_matrix(A)
        diag = A.diagonal().copy()
        diag[diag <= 0] = 1.0
        self.d = 1.0 / np.sqrt(diag)
        As = scaled(A, self.d)
        self.eliminate = [np.asarray(b, int) for b in eliminate]
        sizes = np.array([len(b) for b in self.eliminate], int)
        elim = np.concatenate(self.eliminate) if self.eliminate else np.zeros(0, int)
        self.rest = np.setdiff1d(np.arange(n), elim)
        self.pos_rest = -np.ones(n, int)
        self.pos_rest[self.rest] = np.arange(len(self.rest))
        # each eliminated column's block and place in it, and each block's first row among the eliminated ones
        self.elim_start = np.cumsum(sizes) - sizes
        self.block_index = -np.ones(n, int)
        self.block_index[elim] = np.repeat(np.arange(len(sizes)), sizes)
        self.block_local = -np.ones(n, int)
        self.block_local[elim] = np.arange(len(elim)) - np.repeat(self.elim_start, sizes)
        self.sizes = sizes
        # the blocks' inverses, padded to the widest (nb x w x w): block i is inv_dense[i, :k, :k], k = sizes[i]
        self.inv_dense = self._inverted_blocks(As, elim, sizes) if self.eliminate else np.zeros((0, 0, 0))
        A_rr = As[self.rest][:, self.rest].toarray()
        if len(elim):
            self.Einv = Einv = _block_diagonal(self.inv_dense, sizes)
            A_er = As[elim][:, self.rest].tocsr()
            self.B = (Einv @ A_er).tocsr()  # inv(A_ee) A_er, sparse like A_er
            S = A_rr - (A_er.T @ self.B).toarray()
        else:
            self.B = scipy.sparse.csr_matrix((0, len(self.rest)))
            S = A_rr
        S = 0.5 * (S + S.T)
        self.Sigma_rr = self._spd_inverse(S) if len(self.rest) else np.zeros((0, 0))
        self.elim = elim

    def _inverted_blocks(self, As, elim: np.ndarray, sizes: np.ndarray) -> np.ndarray:
        """The inverses of As's eliminated diagonal blocks (photo poses: six; lines: one each), nb x w x w padded
        with zeros to the widest, the blocks of one size at once; raises SingularNormalMatrix naming the first
        singular one."""
        # the blocks' entries gathered from As's rows at once (hundreds of one-entry blocks for the lines)
        A_e = As[elim].tocoo()
        blk = self.block_index[elim][A_e.row]
        inside = self.block_index[A_e.col] == blk
        width = int(sizes.max())
        dense = np.zeros((len(sizes), width, width))
        dense[blk[inside], self.block_local[elim][A_e.row[inside]], self.block_local[A_e.col[inside]]] = A_e.data[inside]
        out = np.zeros_like(dense)
        for size in np.unique(sizes):
            idx = np.flatnonzero(sizes == size)
            w, V = np.linalg.eigh(dense[idx, :size, :size])
            bad = w[:, 0] <= RCOND_SINGULAR * np.maximum(w[:, -1], 1e-300)
            if bad.any():
                k = idx[int(np.argmax(bad))]
                v = np.zeros(self.n)
                v[self.eliminate[k]] = V[int(np.argmax(bad)), :, 0]
                raise SingularNormalMatrix(v)
            out[idx, :size, :size] = np.einsum("bij,bj,bkj->bik", V, 1.0 / w, V)
        return out

    def _init_dense(self, A: np.ndarray) -> None:
        diag = np.diag(A).copy()
        diag[diag <= 0] = 1.0
        self.d = 1.0 / np.sqrt(diag)
        As = self.d[:, None] * A * self.d[None, :]
        self.rest = np.arange(self.n)
        self.pos_rest = np.arange(self.n)
        self.eliminate = []
        self.elim = np.zeros(0, int)
        self.Sigma_rr = self._spd_inverse(0.5 * (As + As.T))

    def _spd_inverse(self, S: np.ndarray) -> np.ndarray:
        c, info = scipy.linalg.lapack.dpotrf(S, lower=False)
        if info != 0:
            raise SingularNormalMatrix(self._null_of_rest(S))
        rcond, _ = scipy.linalg.lapack.dpocon(c, np.abs(S).sum(axis=0).max())
        if rcond < RCOND_SINGULAR:
            raise SingularNormalMatrix(self._null_of_rest(S))
        return scipy.linalg.cho_solve((np.triu(c), False), np.eye(len(S)))

    def _null_of_rest(self, S) -> np.ndarray:
        w = np.linalg.eigh(S)[1][:, 0]
        v = np.zeros(self.n)
        v[self.rest] = w
        return v

    def block(self, idx) -> np.ndarray:
        """inv(A)[idx][:, idx] for indices inside one eliminated block or inside the rest."""
        idx = np.asarray(idx, int)
        if len(idx) == 0:
            return np.zeros((0, 0))
        if self.pos_rest[idx[0]] >= 0:
            p = self.pos_rest[idx]
            S = self.Sigma_rr[np.ix_(p, p)]
        else:
            bi = self.block_index[idx[0]]
            local = self.block_local[idx]
            Bj = self.B[self._elim_rows(bi)]  # a photo couples only to what it sees
            nz = np.unique(Bj.indices)
            Bd = Bj[:, nz].toarray()
            full = self._inv_block(bi) + Bd @ self.Sigma_rr[np.ix_(nz, nz)] @ Bd.T
            S = full[np.ix_(local, local)]
        d = self.d[idx]
        return d[:, None] * S * d[None, :]

    def joint_block(self, idx) -> np.ndarray:
        """inv(A)[idx][:, idx] for indices in the rest and at most one eliminated block (a body and one photo).

        With B = inv(A_ee) A_er and Sigma the inverse of the Schur complement,
        inv(A) = [[inv(A_ee) + B Sigma B^T, -B Sigma], [-Sigma B^T, Sigma]].
        """
        idx = np.asarray(idx, int)
        in_rest = self.pos_rest[idx] >= 0
        if in_rest.all():
            return self.block(idx)
        blocks = np.unique(self.block_index[idx[~in_rest]])
        if len(blocks) > 1:
            raise ValueError("joint_block takes indices of one eliminated block at most")
        bi = int(blocks[0])
        Bj = self.B[self._elim_rows(bi)].toarray()
        local = self.block_local[idx[~in_rest]]
        pr = self.pos_rest[idx[in_rest]]
        ee = (self._inv_block(bi) + Bj @ self.Sigma_rr @ Bj.T)[np.ix_(local, local)]
        er = -Bj[local] @ self.Sigma_rr[:, pr]
        rr = self.Sigma_rr[np.ix_(pr, pr)]
        order = np.concatenate([np.flatnonzero(~in_rest), np.flatnonzero(in_rest)])
        S = np.empty((len(idx), len(idx)))
        S[np.ix_(order, order)] = np.block([[ee, er], [er.T, rr]])
        d = self.d[idx]
        return d[:, None] * S * d[None, :]


    def _inv_block(self, bi: int) -> np.ndarray:
        """The inverse of eliminated block bi of As."""
        k = self.sizes[bi]
        return self.inv_dense[bi, :k, :k]

    def _elim_rows(self, bi: int) -> np.ndarray:
        """Block bi's rows among the eliminated columns (of B)."""
        return self.elim_start[bi] + np.arange(len(self.eliminate[bi]))

    def solve(self, V: np.ndarray) -> np.ndarray:
        """inv(A) V for a matrix V (n x k): with the scaled blocks, ``t = S (v_r - B^T v_e)``, then
        ``[Einv v_e - B t, t]``."""
        Vs = self.d[:, None] * np.asarray(V, float).reshape(self.n, -1)
        out = np.zeros_like(Vs)
        if not len(self.elim):
            out[self.rest] = self.Sigma_rr @ Vs[self.rest]
        else:
            ve = Vs[self.elim]
            t = self.Sigma_rr @ (Vs[self.rest] - self.B.T @ ve)
            out[self.rest] = t
            out[self.elim] = self.Einv @ ve - self.B @ t
        return self.d[:, None] * out

    #: rows of J whose hat blocks are formed together (their columns' union bounds the work)
    HAT_CHUNK = 256
    #: up to this many entries the rest's columns of the Jacobian are formed dense whole (8 MiB), not in chunks
    HAT_DENSE_ENTRIES = 2**20

    def hat_blocks(self, J, groups: list[np.ndarray]) -> list[np.ndarray]:
        """The diagonal blocks ``(J inv(A) J^T)[g][:, g]`` of the hat matrix, one for each group g of rows of J
        (the Jacobian A = J^T J was formed from): how much each mark's own residual is pulled towards it (its
        leverage). The rows of one group may touch one eliminated block at most (a mark's rows: its photo's pose,
        or its line's parameter).

        With the eliminated columns e and the rest r of the scaled Jacobian Js = J D, inv(As) =
        [[Einv + B S B^T, -B S], [-S B^T, S]] gives ``j inv(As) j'^T = je Einv je'^T + w S w'^T`` with
        ``w = jr - je B``: the photo blocks' own part and a product over the rest's few columns a row touches.
        """
        dense = not scipy.sparse.issparse(J) and not len(self.elim)
        if dense:  # a small problem: inv(As) is Sigma_rr whole
            W = np.asarray(J) * self.d[None, :]
        else:
            Js = scipy.sparse.csr_matrix(J, copy=True)
            Js.data *= self.d[Js.indices]  # the columns scaled as A was
            W = Js[:, self.rest]
            if len(self.elim):
                Je = Js[:, self.elim].tocsr()
                W = (W - Je @ self.B).tocsr()
        sizes = np.array([len(g) for g in groups], int)
        # every (group, i, j) entry as a pair of rows (a, b), in group order
        squares = sizes**2
        gi = np.repeat(np.arange(len(groups)), squares)
        local = np.arange(len(gi)) - np.repeat(np.cumsum(squares) - squares, squares)
        ii, jj = local // sizes[gi], local % sizes[gi]
        first = (np.cumsum(sizes) - sizes).astype(int)
        rows = np.concatenate(groups).astype(int) if len(groups) else np.zeros(0, int)
        ra, rb = rows[first[gi] + ii], rows[first[gi] + jj]
        if dense:
            vals = np.einsum("ij,ij->i", (W @ self.Sigma_rr)[ra], W[rb])
        else:
            vals = self._eliminated_part(Je, ra, rb) if len(self.elim) else np.zeros(len(ra))
            if W.shape[0] * W.shape[1] <= self.HAT_DENSE_ENTRIES:  # few columns left (a photo of lines): at once
                Wd = W.toarray()
                vals += np.einsum("ij,ij->i", (Wd @ self.Sigma_rr)[ra], Wd[rb])
            else:
                vals += self._rest_part(W, sizes, gi, ii, jj, first, rows)
        out = [None] * len(groups)
        starts = np.cumsum(squares) - squares
        for size in np.unique(sizes):  # the blocks of one size at once
            which = np.flatnonzero(sizes == size)
            H = vals[starts[which][:, None] + np.arange(size * size)].reshape(-1, size, size)
            H = 0.5 * (H + H.transpose(0, 2, 1))
            for g, h in zip(which, H):
                out[g] = h
        return out

    def _rest_part(self, W, sizes, gi, ii, jj, first, rows) -> np.ndarray:
        """``w_a S w_b^T`` for every entry (group gi, i, j): a chunk of up to HAT_CHUNK rows at a time, over the
        union of the rest's columns they touch (a photo's rows touch its shapes' and its body's only)."""
        vals = np.zeros(len(gi))
        ends = np.cumsum(sizes)
        entry_ends = np.cumsum(sizes**2)
        start = 0
        while start < len(sizes):
            stop = max(start + 1, int(np.searchsorted(ends, ends[start] - sizes[start] + self.HAT_CHUNK, "right")))
            chunk = rows[first[start] : ends[stop - 1]]
            Wc = W[chunk]
            nz = np.unique(Wc.indices)
            Wd = Wc[:, nz].toarray()
            T = Wd @ self.Sigma_rr[np.ix_(nz, nz)]
            sel = slice(entry_ends[start] - sizes[start] ** 2, entry_ends[stop - 1])
            la = first[gi[sel]] + ii[sel] - first[start]
            lb = first[gi[sel]] + jj[sel] - first[start]
            vals[sel] = np.einsum("ij,ij->i", T[la], Wd[lb])
            start = stop
        return vals

    def _eliminated_part(self, Je, ra: np.ndarray, rb: np.ndarray) -> np.ndarray:
        """``je_a Einv je_b^T`` for the row pairs (ra, rb) of Je (the eliminated columns, in their blocks' order):
        each row touches one block at most, so each is a short dense vector in its block, and a pair in two blocks
        gives 0."""
        width = self.inv_dense.shape[1]
        block_of, local_of = self.block_index[self.elim], self.block_local[self.elim]
        row_of = np.repeat(np.arange(Je.shape[0]), np.diff(Je.indptr))
        dense = np.zeros((Je.shape[0], width))
        dense[row_of, local_of[Je.indices]] = Je.data
        row_block = -np.ones(Je.shape[0], int)
        row_block[row_of] = block_of[Je.indices]
        inv = self.inv_dense
        same = (row_block[ra] == row_block[rb]) & (row_block[ra] >= 0)
        out = np.zeros(len(ra))
        a, b = ra[same], rb[same]
        out[same] = np.einsum("pi,pij,pj->p", dense[a], inv[row_block[a]], dense[b])
        return out


def scaled(A, s: np.ndarray):
    """diag(s) A diag(s) for a CSR or CSC matrix A, entry by entry, in A's format (two sparse products with
    diagonal matrices cost several times as much). Each entry is scaled by its row's s, then its column's, as
    those products do: never s_i s_j at once, which overflows where an absurd photo's columns are tiny."""
    out = A.copy()
    major = np.repeat(s, np.diff(out.indptr))  # the row's (CSR) or the column's (CSC) of each entry
    by_row, by_col = (major, s[out.indices]) if scipy.sparse.isspmatrix_csr(out) else (s[out.indices], major)
    out.data *= by_row
    out.data *= by_col
    return out


def _block_diagonal(dense: np.ndarray, sizes: np.ndarray) -> scipy.sparse.csr_matrix:
    """The block-diagonal matrix of square blocks, block i the top-left sizes[i] x sizes[i] of dense[i] (nb x w x w),
    built at once (scipy.sparse.block_diag converts each block: slow for the hundreds of one-parameter blocks that
    lines give)."""
    nb, w = dense.shape[:2]
    starts = np.cumsum(sizes) - sizes
    i, j = np.arange(w)[None, :, None], np.arange(w)[None, None, :]
    inside = np.broadcast_to((i < sizes[:, None, None]) & (j < sizes[:, None, None]), dense.shape)
    rows = np.broadcast_to(starts[:, None, None] + i, dense.shape)[inside]
    cols = np.broadcast_to(starts[:, None, None] + j, dense.shape)[inside]
    n = int(sizes.sum())
    return scipy.sparse.csr_matrix((dense[inside], (rows, cols)), shape=(n, n))
