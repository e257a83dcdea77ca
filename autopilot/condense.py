"""The MPC's prediction model condensed: the states eliminated by a backward recursion.

Pure functions of the model data (no solver, no state); :class:`autopilot.mpc.AdaptiveMPC` calls
:func:`condense` on every model update and adds the move cost and the move blocking.

One input per step (``u_0 .. u_{N-1}``), prediction ``x_{k+1} = Ad x_k + Bd u_k + d`` from
``x_0 = x``, target ``[x_ss; u_ss] = T^{-1} [d; r]`` (``X_d, X_r`` its state rows, ``U_d, U_r``
its input rows), stage weight ``Q_k = Qx`` for ``hw <= k <= N-1`` (0 before the window) and the
terminal cost ``|[x_N - x_ss; u_{N-1} - u_ss]|^2_Pf`` with ``Pf = [[Pxx, Pxu], [Pux, Puu]]``.
With ``x_k = z_k w + sum_{j<k} Gam_{k-1-j} u_j``, ``Gam_m = Ad^m Bd``, the free response
``z_k = [Ad^k | Psi_k - X_d | -X_r]`` of ``w = [x; d; r]`` (``Psi_k = sum_{i<k} Ad^i``) and
``z_u = [0 | -U_d | -U_r]`` the free part of ``u_{N-1} - u_ss``, half the cost is
``1/2 u^T H u + u^T F w + const`` with, for ``j <= i``::

    H_ij = Bd^T L_{i+1} Gam_{i-j}   (+ the terminal coupling of u_{N-1}, below)
    F_j  = Bd^T lam_{j+1}           (+ Pux z_N + Puu z_u for j = N-1)

where the backward recursions of the cost-to-go weights, from ``L_N = Pxx`` and
``lam_N = Pxx z_N + Pxu z_u``, are::

    L_k   = Q_k + Ad^T L_{k+1} Ad
    lam_k = Q_k z_k + Ad^T lam_{k+1}

and ``u_{N-1}``'s own terminal terms add ``Pux Gam_{N-1-j}`` to block row N-1 (its transpose to
block column N-1) and ``Puu`` to the last diagonal block. That is ``O(N)`` products of 13 x 13
matrices and one ``(4N x 13) (13 x 4N)`` product for every ``Y_i Gam_m``, against the
``O(N^2)`` sums of ``S_k^T Qx S_k`` of the prediction matrices ``S_k`` written out
(tests/test_mpc.py pins the two to each other).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from autopilot.lib.model import NU, NX

NY = 4
#: columns of the condensed linear term from the model: w = [x; d; r] (u_prev's are the moves')
NWM = 2 * NX + NY


def powers(Ad: np.ndarray, n: int) -> np.ndarray:
    """``Ad^m`` for m = 0..n, (n + 1, 13, 13), by batched doubling (log2 n batched products)."""
    out = np.empty((n + 1,) + Ad.shape)
    out[0] = np.eye(Ad.shape[0])
    if n >= 1:
        out[1] = Ad
    m = 1
    while m < n:
        hi = min(2 * m, n)
        np.matmul(out[m], out[1:hi - m + 1], out=out[m + 1:hi + 1])
        m = hi
    return out


def mirror_index(n_steps: int) -> np.ndarray:
    """Flat indices into ``R = Y Gam`` ((4N, 4N), ``R[4i + a, 4m + b] = (Y_i Gam_m)[a, b]``) that
    lay out the symmetric ``H``: ``H[4i + a, 4j + b] = R[4i + a, 4(i - j) + b]`` for ``j <= i``
    and its transpose above the diagonal."""
    n = NU * n_steps
    r, c = np.divmod(np.arange(n), NU)  # block and offset of each row / column
    i, a = r[:, None], c[:, None]
    j, b = r[None, :], c[None, :]
    low = j <= i
    row = np.where(low, NU * i + a, NU * j + b)
    col = np.where(low, NU * (i - j) + b, NU * (j - i) + a)
    return (row * n + col).astype(np.intp)


def condense(Ad: np.ndarray, Bd: np.ndarray, Pf: np.ndarray, target_map: np.ndarray,
             Qx: np.ndarray, hp: int, hw: int,
             index: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """The condensed cost of one input per step (module docstring): ``H`` (4N, 4N) and ``F``
    (4N, 30), the map of ``[x; d; r]``. ``Qx`` is diagonal (the MPC's ``C^T Q C + eps_x I``);
    ``index``: :func:`mirror_index` of ``hp`` (computed when not given)."""
    N = int(hp)
    Apow = powers(Ad, N)
    Psi = np.zeros_like(Apow)
    np.cumsum(Apow[:N], axis=0, out=Psi[1:])
    Gam = Apow[:N] @ Bd  # (N, 13, 4)
    Xd, Xr = target_map[:NX, :NX], target_map[:NX, NX:]
    Ud, Ur = target_map[NX:, :NX], target_map[NX:, NX:]
    Pxx, Pxu = Pf[:NX, :NX], Pf[:NX, NX:]
    Pux, Puu = Pf[NX:, :NX], Pf[NX:, NX:]
    Z = np.empty((N + 1, NX, NWM))  # free responses z_k of w = [x; d; r]
    Z[:, :, :NX] = Apow
    np.subtract(Psi, Xd, out=Z[:, :, NX:2 * NX])
    Z[:, :, 2 * NX:] = -Xr
    zu = np.zeros((NU, NWM))
    zu[:, NX:2 * NX] = -Ud
    zu[:, 2 * NX:] = -Ur
    q = np.diagonal(Qx)
    if np.count_nonzero(Qx - np.diag(q)):
        raise ValueError("condense: the stage weight Qx must be diagonal")
    QZ = q[:, None] * Z  # (N + 1, 13, 30)
    # backward: L_k = Q_k + Ad^T L_{k+1} Ad, lam_k = Q_k z_k + Ad^T lam_{k+1} (k = N-1 .. 1)
    L = np.empty((N + 1, NX, NX))
    lam = np.empty((N + 1, NX, NWM))
    L[N] = Pxx
    lam[N] = Pxx @ Z[N] + Pxu @ zu
    AdT = np.ascontiguousarray(Ad.T)
    tmp = np.empty((NX, NX))
    for k in range(N - 1, 0, -1):  # (contiguous operands and outputs: BLAS, no copies)
        np.matmul(L[k + 1], Ad, out=tmp)
        np.matmul(AdT, tmp, out=L[k])
        np.matmul(AdT, lam[k + 1], out=lam[k])
        if k >= hw:
            L[k] += Qx
            lam[k] += QZ[k]
    BdT = Bd.T
    Y = BdT @ L[1:]  # (N, 4, 13): Y_i = Bd^T L_{i+1}
    F = (BdT @ lam[1:]).reshape(NU * N, NWM)
    F[NU * (N - 1):] += Pux @ Z[N] + Puu @ zu
    R = Y.reshape(NU * N, NX) @ Gam.transpose(1, 0, 2).reshape(NX, NU * N)
    H = R.ravel().take(mirror_index(N) if index is None else index)
    # u_{N-1} in the terminal cost: Pux Gam_{N-1-j} on block row N-1, its transpose on block
    # column N-1, Puu on the corner
    c = Pux @ Gam[::-1].transpose(1, 0, 2).reshape(NX, NU * N)  # (4, 4N)
    H[NU * (N - 1):] += c
    H[:, NU * (N - 1):] += c.T
    H[NU * (N - 1):, NU * (N - 1):] += Puu
    return H, F


def block_expansion(blocks: Sequence[int]) -> np.ndarray:
    """``E`` (4N, 4 nb): the inputs of every step from the held ones, ``u = E v`` (block b held
    ``blocks[b]`` steps)."""
    step_block = np.repeat(np.arange(len(blocks)), blocks)
    return np.kron(np.eye(len(blocks))[step_block], np.eye(NU))


def block_sum(H: np.ndarray, F: np.ndarray, E: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The condensed cost of held inputs (move blocking, ``u = E v``, :func:`block_expansion`):
    ``E^T H E`` and ``E^T F``."""
    ET = E.T
    return ET @ H @ E, ET @ F


#: At most this many free inputs, :class:`GatherCondensation` is the cheaper (measured on the
#: R-50 at Hp 25: 0.12 ms for auto_blocks' 8 against 0.30 ms by :func:`condense` and E^T H E;
#: every step free, 25 inputs, 2.2 ms against 0.26)
GATHER_MAX_BLOCKS = 12


class GatherCondensation:
    """The condensed cost of held inputs read off one batched power and one gather (few blocks).

    Every predicted ``x_k = Phi_k x + Psi_k d + S_k v`` comes from the powers of
    ``Z = [[Ad, Bd, I], [0, I, 0], [0, 0, I]]``, whose top rows are ``[Ad^k | Gam_k | Psi_k]``
    with ``Gam_k = Psi_k Bd`` (a unit input held k steps): block b's column of ``S_k`` is
    ``Gam_{k - s_b} - Gam_{k - min(e_b, k)}`` (block b spans steps ``s_b .. e_b - 1``). The
    index arrays are fixed here; a call is a doubling of the powers' top rows (the only rows
    read; one 2-D product a level), two gathers and two products,
    ``sum_k S_k^T Qx S_k`` written out (its cost grows with the number of blocks times the
    horizon). Same result as :func:`condense` then :func:`block_sum` (tests/test_mpc.py).
    """

    def __init__(self, hp: int, hw: int, blocks: Sequence[int], Qx: np.ndarray) -> None:
        N, nb = int(hp), len(blocks)
        nv = NU * nb
        na = NX + NU
        self.hp, self.nv = N, nv
        starts = np.concatenate([[0], np.cumsum(blocks)[:-1]])
        ends = np.concatenate([starts[1:], [N]])
        k = np.arange(N + 1)[:, None]
        idx_hi = np.maximum(k - starts[None, :], 0)  # x_k's response to block b's input:
        idx_lo = np.maximum(k - ends[None, :], 0)  # Gam[k - s_b] - Gam[k - min(e_b, k)]
        stage = np.arange(hw, N)
        nz = na + NX
        pz = NX * nz  # one power's top rows
        size = (N + 1) * pz
        t_off, zero, one = size, size + na * na, size + na * na + 1
        # the gather's source: the powers' top rows (a view: the doubling writes them in
        # place), T^{-1}, a zero and a one. Z's lower rows [0 I 0; 0 0 I] are every power's,
        # so the top rows are all that is kept: top(Z^(j+m)) = top(Z^j) Z^m, one 2-D product
        # a doubling (a third of the full powers' products and their memory)
        self._src = np.zeros(size + na * na + 2)
        self._src[one] = 1.0
        self._Zp = self._src[:size].reshape(N + 1, NX, nz)
        self._Zp[0, :, :NX] = np.eye(NX)
        self._Zp[1, :, na:] = np.eye(NX)
        self._Zm = np.eye(nz)  # Z^m whole: its top rows copied in, its lower rows Z's
        ks = np.concatenate([stage, [N]])  # stage rows, then the terminal state's
        ncol = nv + NWM
        hi_idx = np.full((ks.size, NX, ncol), zero, dtype=np.intp)
        lo_idx = np.full((ks.size, NX, ncol), zero, dtype=np.intp)
        i = np.arange(NX)[None, :, None]
        kk = ks[:, None, None]
        jj = np.arange(NU)
        hb = idx_hi[ks][:, None, :, None]  # (nk, 1, nb, 1)
        lb = idx_lo[ks][:, None, :, None]
        hi_idx[:, :, :nv] = (hb * pz + i[..., None] * nz + NX + jj).reshape(ks.size, NX, nv)
        lo_idx[:, :, :nv] = (lb * pz + i[..., None] * nz + NX + jj).reshape(ks.size, NX, nv)
        c13 = np.arange(NX)[None, None, :]
        hi_idx[:, :, nv:nv + NX] = kk * pz + i * nz + c13  # Phi_k
        hi_idx[:, :, nv + NX:nv + 2 * NX] = kk * pz + i * nz + na + c13  # Psi_k ...
        lo_idx[:, :, nv + NX:nv + 2 * NX] = t_off + i * na + c13  # ... minus Tinv[x, d]
        lo_idx[:, :, nv + 2 * NX:] = t_off + i * na + NX + jj[None, None, :]  # -Tinv[x, r]
        term_hi = np.full((NU, ncol), zero, dtype=np.intp)
        term_lo = np.full((NU, ncol), zero, dtype=np.intp)
        term_hi[jj, nv - NU + jj] = one  # u_{N-1} = the last block's input ...
        iu = (NX + jj)[:, None]
        term_lo[:, nv + NX:nv + 2 * NX] = t_off + iu * na + np.arange(NX)  # ... minus u_ss
        term_lo[:, nv + 2 * NX:] = t_off + iu * na + NX + jj
        self._gather_hi = np.concatenate([hi_idx.reshape(-1, ncol), term_hi])
        self._gather_lo = np.concatenate([lo_idx.reshape(-1, ncol), term_lo])
        self._qrow = np.tile(np.diagonal(Qx), stage.size)[:, None]

    def __call__(self, Ad: np.ndarray, Bd: np.ndarray, Pf: np.ndarray,
                 target_map: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``H`` (4 nb, 4 nb) and ``F`` (4 nb, 30), as :func:`condense` + :func:`block_sum`."""
        N, nv = self.hp, self.nv
        Zp, Zm = self._Zp, self._Zm
        nz = Zm.shape[0]
        Zp[1, :, :NX] = Ad
        Zp[1, :, NX:NX + NU] = Bd
        m = 1
        while m < N:
            hi = min(2 * m, N)
            Zm[:NX] = Zp[m]
            np.matmul(Zp[1:hi - m + 1].reshape(-1, nz), Zm,
                      out=Zp[m + 1:hi + 1].reshape(-1, nz))
            m = hi
        src = self._src  # (Zp is its head)
        src[Zp.size:Zp.size + target_map.size] = target_map.ravel()
        rows = src.take(self._gather_hi)
        rows -= src.take(self._gather_lo)  # [stage rows; terminal rows]
        ns = rows.shape[0] - (NX + NU)
        stage, term = rows[:ns], rows[ns:]
        G = (stage[:, :nv] * self._qrow).T @ stage
        G += term[:, :nv].T @ (Pf @ term)
        return G[:, :nv], G[:, nv:]
