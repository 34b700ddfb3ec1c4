"""Linear algebra along a tree of degrees of freedom: the L^T diag L factorization and solve of a
symmetric matrix that couples a dof only with its ancestors (the local search's normal
equations, :mod:`kernels.gauss_newton`), so that nothing fills in. Each matrix is a row
(b, i) of a packed lower triangle (B, R, D (D + 1) / 2)."""

import warp as wp

__all__ = ["tri", "tree_factor", "tree_solve", "tree_solve_rows"]


@wp.func
def tri(r: int, c: int) -> int:
    """Index of (r, c), r >= c, in a packed lower triangle."""
    return r * (r + 1) // 2 + c


@wp.func
def tree_factor(dof_parent: wp.array[wp.int32], D: int, a: wp.array3d[float], b: int, i: int):
    """Row (b, i) of ``a`` (a packed lower triangle, D dofs), zero except between a dof and its
    ancestors in ``dof_parent``, factored in place as L^T diag L with L unit lower triangular
    (the diagonal keeps diag, the rest L): MuJoCo's mj_factorM, with no fill-in on a tree."""
    for kr in range(D):
        k = D - 1 - kr
        dk = wp.max(a[b, i, tri(k, k)], 1.0e-30)
        a[b, i, tri(k, k)] = dk
        p = dof_parent[k]
        while p >= 0:
            t_kp = tri(k, p)
            tmp = a[b, i, t_kp] / dk
            c = p
            while c >= 0:
                t_pc = tri(p, c)
                a[b, i, t_pc] = a[b, i, t_pc] - tmp * a[b, i, tri(k, c)]
                c = dof_parent[c]
            a[b, i, t_kp] = tmp
            p = dof_parent[p]


@wp.func
def tree_solve(dof_parent: wp.array[wp.int32], D: int, f: wp.array3d[float], x: wp.array3d[float], b: int, i: int):
    """x[b, i, 0:D] <- (L^T diag L)^-1 x[b, i, 0:D] for the factors :func:`tree_factor` left in ``f``."""
    for kr in range(D):  # L^T y = x
        k = D - 1 - kr
        v = x[b, i, k]
        p = dof_parent[k]
        while p >= 0:
            x[b, i, p] = x[b, i, p] - f[b, i, tri(k, p)] * v
            p = dof_parent[p]
    for k in range(D):  # diag z = y
        x[b, i, k] = x[b, i, k] / f[b, i, tri(k, k)]
    for k in range(D):  # L x = z
        v = x[b, i, k]
        p = dof_parent[k]
        while p >= 0:
            v -= f[b, i, tri(k, p)] * x[b, i, p]
            p = dof_parent[p]
        x[b, i, k] = v


@wp.kernel
def tree_solve_rows(
    # Model:
    dof_parent: wp.array[wp.int32],  # (D,)
    # Data in/out:
    a_inout: wp.array3d[float],  # (B, R, D (D + 1) / 2) packed matrices, left factored
    x_inout: wp.array3d[float],  # (B, R, D) right-hand sides, left solved
):
    """:func:`tree_factor` then :func:`tree_solve` of every row (a test kernel)."""
    b, i = wp.tid()
    D = x_inout.shape[2]
    tree_factor(dof_parent, D, a_inout, b, i)
    tree_solve(dof_parent, D, a_inout, x_inout, b, i)
