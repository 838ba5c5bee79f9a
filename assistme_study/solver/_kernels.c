/*
 * Compiled kernels of the policy-iteration solver (assistme_study.solver).
 *
 * Plain C99 functions called through ctypes (see _fast.py); the module init below only
 * makes the shared object a valid Python extension so that setuptools can build and
 * install it. Every kernel has a NumPy twin in iterate.py, which is the reference: the
 * tests run both and compare.
 *
 * Conventions (all arrays C-contiguous):
 *   N       number of states, n_x per speed row (flat index s = j * n_x + i)
 *   X       int32 [N]        next column of state s (deterministic: x' = x + v dt)
 *   vnext   int32 [n_v * n_c] next speed row of row j for requested speed m, so the
 *                            successor of (s, m) is vnext[j * n_c + m] * n_x + X[s]
 *   cidx    int32 [n_u * nk] requested-speed index m of control a and demand k
 *                            (only the nk demands of positive probability)
 *   prob    double [nk]      probabilities of those demands
 *   pref    int32 [n_u]      control indices in tie-break order (smallest |u|, then u)
 *   masks   uint8 [N]        0 / 1
 *   safe    uint8 [N * n_u]  control a keeps every successor of s in the solvable set
 *                            (state-major, so that one state's data are contiguous)
 *
 * Return codes: 0 ok, -1 out of memory, 1 the policy leaves the solvable set (improper),
 * 2 a closed class without exit (singular system: improper policy), 3 the iterative solve
 * of a large strongly connected component ran out of its work budget (or missed tol),
 * 4 the iteration limit, 5 a value that is not finite and positive.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

/* Hot loops get AVX2 / AVX-512 clones picked at load time (GCC on x86-64 glibc, which has
 * ifunc); elsewhere they are plain C. With -ffp-contract=off (setup.py) every clone rounds
 * alike, so the results do not depend on the processor. */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__GLIBC__)
#define HOT __attribute__((target_clones("avx512f", "avx2", "default")))
#else
#define HOT
#endif

typedef int32_t i32;
typedef int64_t i64;
typedef uint8_t u8;


/* ------------------------------------------------------------------------------------ */
/* The greedy step (policy improvement, initial policy).                                */
/* ------------------------------------------------------------------------------------ */

/*
 * The greedy step shared by policy improvement and the initial policy. For every active
 * state: Q[a] = sum_k p_k V(successor of (s, a, k)) (+ add[s]) for the eligible controls
 * (safe, and when `level` is given, with some successor below level[s]), qmin = min Q,
 * and the first control in preference order with Q <= qmin + rtol |qmin| wins
 * (iterate.greedy). Writes policy[s] and qmin[s] for the active states only (pref[0]
 * where no control is eligible); returns the number of active states whose control
 * changed, or -1 when out of memory.
 *
 * One speed row at a time: all states of row j share the next-row table vnext[j], so the
 * post-decision values h_m(i) = V(vnext[j, m], X[j, i]) of the row are gathered once per
 * requested speed m, and every control's Q is a short, vectorisable sum over the row.
 * all_safe = 1 skips the safe mask (every control safe, the usual case).
 */
HOT static i64 greedy_rows(i32 N, i32 n_x, i32 n_c, i32 n_u, i32 nk,
                              const i32 *restrict X, const i32 *restrict vnext,
                              const i32 *restrict cidx, const double *restrict prob,
                              const double *restrict add, const u8 *restrict active,
                              const u8 *restrict safe, i32 all_safe,
                              const i32 *restrict pref, const double *restrict V,
                              const double *restrict level, double rtol,
                              i32 *restrict policy, double *restrict qmin)
{
    i64 changed = -1;
    const i32 n_v = n_x ? N / n_x : 0;
    i32 *slot = malloc(sizeof(i32) * (size_t)(n_c ? n_c : 1)); /* m -> row of hb, or -1 */
    i32 *used = malloc(sizeof(i32) * (size_t)(n_c ? n_c : 1));
    i32 *pc = malloc(sizeof(i32) * (size_t)(n_u * nk > 0 ? n_u * nk : 1));
    double *hb = malloc(sizeof(double) * (size_t)(n_c ? n_c : 1) * (size_t)n_x);
    double *Q = malloc(sizeof(double) * (size_t)(n_u ? n_u : 1) * (size_t)n_x);
    double *lo = malloc(sizeof(double) * (size_t)n_x);
    double *best = malloc(sizeof(double) * (size_t)n_x);
    double *thr = malloc(sizeof(double) * (size_t)n_x);
    i32 *win = malloc(sizeof(i32) * (size_t)n_x);
    if (!slot || !used || !pc || !hb || !Q || !lo || !best || !thr || !win) goto done;
    i32 n_used = 0;
    for (i32 m = 0; m < n_c; m++) slot[m] = -1;
    for (i32 p = 0; p < n_u; p++)
        for (i32 k = 0; k < nk; k++) {
            i32 m = cidx[(i64)pref[p] * nk + k];
            if (slot[m] < 0) {
                slot[m] = n_used;
                used[n_used++] = m;
            }
            pc[p * nk + k] = slot[m];
        }
    changed = 0;
    for (i32 j = 0; j < n_v; j++) {
        const i64 r0 = (i64)j * n_x;
        int any = 0;
        for (i32 i = 0; i < n_x && !any; i++) any = active[r0 + i];
        if (!any) continue;
        const i32 *vn = vnext + (i64)j * n_c;
        const i32 *Xr = X + r0;
        for (i32 u = 0; u < n_used; u++) {
            const double *src = V + (i64)vn[used[u]] * n_x;
            double *h = hb + (i64)u * n_x;
            for (i32 i = 0; i < n_x; i++) h[i] = src[Xr[i]];
        }
        for (i32 i = 0; i < n_x; i++) {
            best[i] = INFINITY;
            win[i] = -1;
        }
        const double *g = add ? add + r0 : NULL;
        const double *lv = level ? level + r0 : NULL;
        for (i32 p = 0; p < n_u; p++) {
            double *q = Q + (i64)p * n_x;
            const double *h0 = hb + (i64)pc[p * nk] * n_x;
            const double p0 = prob[0];
            if (nk == 2 && g && !lv) { /* the common case, fused into one pass */
                const double *h1 = hb + (i64)pc[p * nk + 1] * n_x;
                const double p1 = prob[1];
                for (i32 i = 0; i < n_x; i++) {
                    double v = p0 * h0[i];
                    v += p1 * h1[i];
                    v += g[i];
                    q[i] = v;
                }
            } else {
                for (i32 i = 0; i < n_x; i++) q[i] = p0 * h0[i];
                if (lv)
                    for (i32 i = 0; i < n_x; i++) lo[i] = h0[i];
                for (i32 k = 1; k < nk; k++) {
                    const double *hk = hb + (i64)pc[p * nk + k] * n_x;
                    const double pk = prob[k];
                    for (i32 i = 0; i < n_x; i++) q[i] += pk * hk[i];
                    if (lv)
                        for (i32 i = 0; i < n_x; i++) lo[i] = hk[i] < lo[i] ? hk[i] : lo[i];
                }
                if (g)
                    for (i32 i = 0; i < n_x; i++) q[i] += g[i];
                if (lv)
                    for (i32 i = 0; i < n_x; i++)
                        if (!(lo[i] < lv[i])) q[i] = INFINITY;
            }
            if (!all_safe) {
                const i32 a = pref[p];
                for (i32 i = 0; i < n_x; i++)
                    if (!safe[(r0 + i) * n_u + a]) q[i] = INFINITY;
            }
            for (i32 i = 0; i < n_x; i++) best[i] = q[i] < best[i] ? q[i] : best[i];
        }
        for (i32 i = 0; i < n_x; i++) thr[i] = best[i] + rtol * fabs(best[i]);
        for (i32 p = 0; p < n_u; p++) {
            const double *q = Q + (i64)p * n_x;
            const i32 a = pref[p];
            for (i32 i = 0; i < n_x; i++)
                if (win[i] < 0 && q[i] <= thr[i]) win[i] = a;
        }
        for (i32 i = 0; i < n_x; i++) {
            if (!active[r0 + i]) continue;
            i32 w = win[i] < 0 ? pref[0] : win[i];
            if (w != policy[r0 + i]) changed++;
            policy[r0 + i] = w;
            qmin[r0 + i] = best[i];
        }
    }
done:
    free(slot);
    free(used);
    free(pc);
    free(hb);
    free(Q);
    free(lo);
    free(best);
    free(thr);
    free(win);
    return changed;
}

/* ------------------------------------------------------------------------------------ */
/* Almost-sure reachability: nested fixed point with a layered backward BFS.            */
/* ------------------------------------------------------------------------------------ */

/*
 * Same result as iterate.reachability (NumPy): with S the candidate set, safe[a, s] says
 * that every successor of (s, a) lies in S; the terminal states form layer 0; layer l
 * holds the states of S not yet reached that have a safe control with a successor in a
 * layer < l. Repeat with S = reached until S is stable. The BFS visits only the
 * predecessors of the last layer, so a layer costs what its frontier touches, not a scan
 * of all states: while every control is safe (S = all states, the usual case) they are
 * enumerated from the model's structure, otherwise from an explicit reverse adjacency
 * over the post-decision successors. The initial
 * policy takes, among the safe controls with a successor in a lower layer, the one whose
 * expected successor layer is smallest (ties within rtol: preference order).
 *
 * Outputs: in_s [N] (the final S), safe [n_u * N], policy [N] (pref[0] on terminal and
 * unreached states), layer [N] (-1 where unreached).
 */
/* Reverse adjacency (CSR by target) of the post-decision successors (s, m), m used. */
static int build_adjacency(i32 N, i32 n_x, i32 n_c, i32 n_v, i32 n_used, const i32 *used,
                           const i32 *X, const i32 *vnext, i64 **start_out, i32 **adj_out)
{
    i64 *start = calloc((size_t)N + 1, sizeof(i64)); /* n_used * N may pass 2^31 */
    i64 n_edges = (i64)n_used * N;
    i32 *adj = malloc(sizeof(i32) * (size_t)(n_edges ? n_edges : 1));
    i64 *fill = malloc(sizeof(i64) * (size_t)(N ? N : 1));
    if (!start || !adj || !fill) {
        free(start);
        free(adj);
        free(fill);
        return -1;
    }
    for (i32 j = 0; j < n_v; j++) {
        const i32 *vn = vnext + (i64)j * n_c;
        for (i32 i = 0; i < n_x; i++) {
            i32 xs = X[(i64)j * n_x + i];
            for (i32 u = 0; u < n_used; u++) start[vn[used[u]] * n_x + xs + 1]++;
        }
    }
    for (i32 t = 0; t < N; t++) start[t + 1] += start[t];
    memcpy(fill, start, sizeof(i64) * (size_t)N);
    for (i32 j = 0; j < n_v; j++) {
        const i32 *vn = vnext + (i64)j * n_c;
        for (i32 i = 0; i < n_x; i++) {
            i32 s = j * n_x + i, xs = X[s];
            for (i32 u = 0; u < n_used; u++) adj[fill[vn[used[u]] * n_x + xs]++] = s;
        }
    }
    free(fill);
    *start_out = start;
    *adj_out = adj;
    return 0;
}

HOT int amk_reach(i32 N, i32 n_x, i32 n_c, i32 n_u, i32 nk, const i32 *X, const i32 *vnext,
              const i32 *cidx,
              const double *prob, const i32 *pref, const u8 *term, double rtol, u8 *in_s,
              u8 *safe, i32 *policy, i32 *layer)
{
    int rc = -1;
    i64 *start = NULL;
    i32 *used = NULL, *adj = NULL, *lay = NULL, *mark = NULL;
    i32 *front = NULL, *cand = NULL, *newl = NULL;
    i32 *prs = NULL, *lastj = NULL, *prow = NULL, *cst = NULL;
    u8 *is_used = calloc((size_t)n_c, 1);
    if (!is_used) goto done;
    i32 n_used = 0;
    for (i32 a = 0; a < n_u; a++)
        for (i32 k = 0; k < nk; k++) is_used[cidx[(i64)a * nk + k]] = 1;
    used = malloc(sizeof(i32) * (size_t)(n_c ? n_c : 1));
    if (!used) goto done;
    for (i32 m = 0; m < n_c; m++)
        if (is_used[m]) used[n_used++] = m;

    lay = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    mark = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    front = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    cand = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    newl = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    if (!lay || !mark || !front || !cand || !newl) goto done;
    const i32 n_v = n_x ? N / n_x : 0;

    /* Predecessors by structure: the rows j that reach row j' (vnext[j, m] = j' for a
     * used m), and in each row the columns that X maps onto a column c, a contiguous
     * range [cst[j][c], cst[j][c+1]) because x' = clip(x + v dt) is non-decreasing in x.
     * Should X not be monotone in a row, the BFS uses an explicit reverse adjacency. */
    int monotone = 1;
    prs = calloc((size_t)n_v + 1, sizeof(i32));
    lastj = malloc(sizeof(i32) * (size_t)(n_v ? n_v : 1));
    prow = malloc(sizeof(i32) * (size_t)(n_v ? n_v : 1) * (size_t)(n_used ? n_used : 1));
    cst = malloc(sizeof(i32) * (size_t)(n_v ? n_v : 1) * ((size_t)n_x + 1));
    if (!prs || !lastj || !prow || !cst) goto done;
    for (i32 j = 0; j < n_v && monotone; j++) {
        const i32 *Xr = X + (i64)j * n_x;
        i32 *cr = cst + (i64)j * (n_x + 1);
        for (i32 i = 1; i < n_x; i++)
            if (Xr[i] < Xr[i - 1]) monotone = 0;
        i32 i = 0;
        for (i32 c = 0; c <= n_x; c++) {
            while (i < n_x && Xr[i] < c) i++;
            cr[c] = i;
        }
    }
    {
        /* CSR of the distinct (j', j) pairs: pass 0 counts, pass 1 fills */
        i32 *fill = malloc(sizeof(i32) * (size_t)(n_v ? n_v : 1));
        if (!fill) goto done;
        for (int pass = 0; pass < 2; pass++) {
            if (pass) {
                for (i32 q = 0; q < n_v; q++) prs[q + 1] += prs[q];
                memcpy(fill, prs, sizeof(i32) * (size_t)(n_v ? n_v : 1));
            }
            for (i32 q = 0; q < n_v; q++) lastj[q] = -1;
            for (i32 j = 0; j < n_v; j++)
                for (i32 u = 0; u < n_used; u++) {
                    const i32 jp = vnext[(i64)j * n_c + used[u]];
                    if (lastj[jp] == j) continue;
                    lastj[jp] = j;
                    if (pass) prow[fill[jp]++] = j;
                    else prs[jp + 1]++;
                }
        }
        free(fill);
    }

    for (i32 s = 0; s < N; s++) in_s[s] = 1;
    for (;;) {
        /* safe controls with respect to S (all of them while S is every state) */
        int all_in = 1;
        for (i32 s = 0; s < N && all_in; s++) all_in = in_s[s];
        if (all_in) {
            memset(safe, 1, (size_t)N * (size_t)n_u);
        } else {
            for (i32 j = 0; j < n_v; j++) {
                const i32 *vn = vnext + (i64)j * n_c;
                for (i32 i = 0; i < n_x; i++) {
                    i32 s = j * n_x + i, xs = X[s];
                    for (i32 a = 0; a < n_u; a++) {
                        u8 ok = 1;
                        for (i32 k = 0; k < nk && ok; k++)
                            ok = in_s[vn[cidx[(i64)a * nk + k]] * n_x + xs];
                        safe[(i64)s * n_u + a] = ok;
                    }
                }
            }
        }
        i32 nfront = 0;
        for (i32 s = 0; s < N; s++) {
            policy[s] = pref[0];
            mark[s] = -1;
            if (term[s]) {
                lay[s] = 0;
                front[nfront++] = s;
            } else {
                lay[s] = INT32_MAX;
            }
        }
        if (!all_in || !monotone) {
            if (!start && build_adjacency(N, n_x, n_c, n_v, n_used, used, X, vnext, &start,
                                          &adj))
                goto done;
        }
        if (all_in) {
            /* every control safe: a predecessor of the frontier is reached at once */
            for (i32 l = 1; nfront > 0; l++) {
                i32 nnew = 0;
                for (i32 f = 0; f < nfront; f++) {
                    const i32 t = front[f];
                    if (monotone) {
                        const i32 jp = t / n_x, ip = t - jp * n_x;
                        for (i32 e = prs[jp]; e < prs[jp + 1]; e++) {
                            const i32 j = prow[e];
                            const i32 *cr = cst + (i64)j * (n_x + 1);
                            for (i32 i = cr[ip]; i < cr[ip + 1]; i++) {
                                const i32 s = j * n_x + i;
                                if (lay[s] != INT32_MAX) continue;
                                lay[s] = l;
                                newl[nnew++] = s;
                            }
                        }
                    } else {
                        for (i64 e = start[t]; e < start[t + 1]; e++) {
                            const i32 s = adj[e];
                            if (lay[s] != INT32_MAX) continue;
                            lay[s] = l;
                            newl[nnew++] = s;
                        }
                    }
                }
                i32 *tmp = front;
                front = newl;
                newl = tmp;
                nfront = nnew;
            }
        }
        for (i32 l = 1; !all_in && nfront > 0; l++) {
            i32 ncand = 0;
            for (i32 f = 0; f < nfront; f++) {
                i32 t = front[f];
                for (i64 e = start[t]; e < start[t + 1]; e++) {
                    i32 s = adj[e];
                    if (lay[s] != INT32_MAX || !in_s[s] || term[s] || mark[s] == l) continue;
                    mark[s] = l;
                    cand[ncand++] = s;
                }
            }
            i32 nnew = 0;
            for (i32 c = 0; c < ncand; c++) {
                i32 s = cand[c], xs = X[s];
                const i32 *vn = vnext + (i64)(s / n_x) * n_c;
                int hit = 0;
                for (i32 a = 0; a < n_u && !hit; a++) {
                    if (!safe[(i64)s * n_u + a]) continue;
                    for (i32 k = 0; k < nk && !hit; k++)
                        hit = lay[vn[cidx[(i64)a * nk + k]] * n_x + xs] < l;
                }
                if (hit) newl[nnew++] = s;
            }
            if (!nnew) break;
            for (i32 q = 0; q < nnew; q++) {
                lay[newl[q]] = l;
                front[q] = newl[q];
            }
            nfront = nnew;
        }
        int same = 1;
        for (i32 s = 0; s < N; s++) {
            u8 r = lay[s] != INT32_MAX;
            if (r != in_s[s]) {
                same = 0;
                in_s[s] = r;
            }
        }
        if (same) break;
    }
    /* initial policy: a lower layer possible, the expected layer least */
    {
        double *layd = malloc(sizeof(double) * (size_t)(N ? N : 1));
        double *scratch = malloc(sizeof(double) * (size_t)(N ? N : 1));
        u8 *act = malloc((size_t)(N ? N : 1));
        int all_safe = 1;
        for (i64 q = 0; q < (i64)N * n_u && all_safe; q++) all_safe = safe[q];
        if (!layd || !scratch || !act) {
            free(layd);
            free(scratch);
            free(act);
            goto done;
        }
        for (i32 s = 0; s < N; s++) {
            layer[s] = in_s[s] ? lay[s] : -1;
            layd[s] = in_s[s] ? (double)lay[s] : INFINITY;
            act[s] = in_s[s] && !term[s];
        }
        i64 ch = greedy_rows(N, n_x, n_c, n_u, nk, X, vnext, cidx, prob, NULL, act, safe,
                             all_safe, pref, layd, layd, rtol, policy, scratch);
        free(layd);
        free(scratch);
        free(act);
        if (ch < 0) goto done;
    }
    rc = 0;
done:
    free(is_used);
    free(used);
    free(start);
    free(adj);
    free(lay);
    free(mark);
    free(front);
    free(cand);
    free(newl);
    free(prs);
    free(lastj);
    free(prow);
    free(cst);
    return rc;
}

/* ------------------------------------------------------------------------------------ */
/* Exact policy evaluation: Tarjan's strongly connected components, solved as popped.   */
/* ------------------------------------------------------------------------------------ */

/* Gaussian elimination with partial pivoting of the dense n x n system A x = b (in place). */
static int dense_solve(i32 n, double *A, double *b)
{
    for (i32 c = 0; c < n; c++) {
        i32 piv = c;
        double best = fabs(A[(i64)c * n + c]);
        for (i32 r = c + 1; r < n; r++) {
            double v = fabs(A[(i64)r * n + c]);
            if (v > best) {
                best = v;
                piv = r;
            }
        }
        if (!(best > 0.0)) return 2;
        if (piv != c) {
            for (i32 q = 0; q < n; q++) {
                double tmp = A[(i64)c * n + q];
                A[(i64)c * n + q] = A[(i64)piv * n + q];
                A[(i64)piv * n + q] = tmp;
            }
            double tmp = b[c];
            b[c] = b[piv];
            b[piv] = tmp;
        }
        double d = A[(i64)c * n + c];
        for (i32 r = c + 1; r < n; r++) {
            double f = A[(i64)r * n + c] / d;
            if (f == 0.0) continue;
            for (i32 q = c; q < n; q++) A[(i64)r * n + q] -= f * A[(i64)c * n + q];
            b[r] -= f * b[c];
        }
    }
    for (i32 r = n - 1; r >= 0; r--) {
        double acc = b[r];
        for (i32 q = r + 1; q < n; q++) acc -= A[(i64)r * n + q] * b[q];
        b[r] = acc / A[(i64)r * n + r];
    }
    return 0;
}

/*
 * Solve (I - P_pi) x = g on the active states (x = 0 on the others), P_pi the successor
 * distribution of the policy. Tarjan's algorithm pops the strongly connected components
 * of the policy graph sinks first, so when a component is popped every value it depends
 * on outside itself is final: a single state is one division (its self-loop folded in),
 * a component of up to dense_max states a dense LU solve, a larger one Gauss-Seidel
 * sweeps (alternating direction, warm-started from x) until its residual is below tol / 2
 * or the work budget (state updates) runs out. A component with no edge leaving it is a
 * closed class that never terminates: the policy is improper.
 *
 * In: policy [N], active [N], term [N], cost [N], x [N] (warm start; read on the large
 * components only). Out: x [N]; stats [4] = {non-trivial components, largest component,
 * Gauss-Seidel sweeps, 1 if some active value is not finite and positive};
 * out [2] = {max over active states of |g + P x - x|, sum of x over active states}.
 */
HOT int amk_evaluate(i32 N, i32 n_x, i32 n_c, i32 nk, const i32 *X, const i32 *vnext,
                     const i32 *cidx, const double *prob, const double *cost,
                     const u8 *active, const u8 *term, const i32 *policy, double *x,
                     i32 dense_max, double tol, i64 max_work, double *out, i64 *stats)
{
    typedef struct {
        i32 index, low; /* Tarjan's numbers; index = DONE once the component is solved */
    } node_t;
    typedef struct {
        i32 v, e; /* DFS frame: state and next edge */
    } frame_t;
    enum { UNSEEN = -1, DONE = INT32_MAX };
    int rc = -1;
    const i32 n_v = n_x ? N / n_x : 0;
    const i32 SINK = N; /* successors outside the active set: value 0 */
    i32 *succ = malloc(sizeof(i32) * (size_t)(N ? N : 1) * (size_t)(nk ? nk : 1));
    node_t *nd = malloc(sizeof(node_t) * (size_t)(N ? N : 1));
    frame_t *cs = malloc(sizeof(frame_t) * (size_t)(N ? N : 1));
    i32 *stk = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    i32 *loc = malloc(sizeof(i32) * (size_t)(N ? N : 1));
    double *xv = malloc(sizeof(double) * ((size_t)N + 1)); /* x plus the sink */
    double *A = NULL, *rhs = NULL;
    stats[0] = stats[1] = stats[2] = stats[3] = 0;
    if (!succ || !nd || !cs || !stk || !loc || !xv) goto done;
    if (dense_max > 0) {
        A = malloc(sizeof(double) * (size_t)dense_max * (size_t)dense_max);
        rhs = malloc(sizeof(double) * (size_t)dense_max);
        if (!A || !rhs) goto done;
    }
    for (i32 j = 0; j < n_v; j++) {
        const i32 *vn = vnext + (i64)j * n_c;
        for (i32 i = 0; i < n_x; i++) {
            const i32 s = j * n_x + i;
            nd[s].index = UNSEEN;
            if (!active[s]) {
                xv[s] = 0.0;
                continue;
            }
            xv[s] = x[s];
            const i32 *cp = cidx + (i64)policy[s] * nk;
            const i32 xs = X[s];
            i32 *ss = succ + (i64)s * nk;
            for (i32 k = 0; k < nk; k++) {
                i32 t = vn[cp[k]] * n_x + xs;
                if (!active[t]) {
                    if (!term[t]) {
                        rc = 1;
                        goto done;
                    }
                    t = SINK;
                }
                ss[k] = t;
            }
        }
    }
    xv[SINK] = 0.0;
    i32 counter = 0, sp = 0;
    i64 work = 0;
    for (i32 root = 0; root < N; root++) {
        if (!active[root] || nd[root].index != UNSEEN) continue;
        i32 top = 0;
        cs[0].v = root;
        cs[0].e = 0;
        nd[root].index = nd[root].low = counter++;
        stk[sp++] = root;
        while (top >= 0) {
            const i32 v = cs[top].v;
            const i32 e = cs[top].e;
            if (e < nk) {
                cs[top].e = e + 1;
                const i32 w = succ[(i64)v * nk + e];
                if (w == SINK) continue;
                const i32 iw = nd[w].index;
                if (iw == UNSEEN) {
                    nd[w].index = nd[w].low = counter++;
                    stk[sp++] = w;
                    ++top;
                    cs[top].v = w;
                    cs[top].e = 0;
                } else if (iw < nd[v].low) { /* on the stack (DONE never is) */
                    nd[v].low = iw;
                }
                continue;
            }
            --top;
            const i32 lv = nd[v].low, iv = nd[v].index;
            if (top >= 0 && lv < nd[cs[top].v].low) nd[cs[top].v].low = lv;
            if (lv != iv) continue;
            const i32 *sv = succ + (i64)v * nk;
            if (stk[sp - 1] == v) { /* a single state: fold its self-loop */
                --sp;
                nd[v].index = DONE;
                double pself = 0.0, acc = cost[v];
                int exits = 0;
                for (i32 k = 0; k < nk; k++) {
                    if (sv[k] == v) {
                        pself += prob[k];
                    } else {
                        acc += prob[k] * xv[sv[k]];
                        exits = 1;
                    }
                }
                if (!exits) { /* its only successor is itself: never terminates */
                    rc = 2;
                    goto done;
                }
                xv[v] = acc / (1.0 - pself);
                continue;
            }
            /* a non-trivial component: stk[base .. sp-1]; a successor t is a member iff
             * iv <= index[t] < DONE (on the stack above v) */
#define MEMBER(t) ((t) != SINK && nd[t].index >= iv && nd[t].index != DONE)
            i32 base = sp - 1;
            while (stk[base] != v) base--;
            const i32 size = sp - base;
            stats[0]++;
            if (size > stats[1]) stats[1] = size;
            int exits = 0;
            for (i32 q = base; q < sp && !exits; q++) {
                const i32 *sq = succ + (i64)stk[q] * nk;
                for (i32 k = 0; k < nk; k++)
                    if (!MEMBER(sq[k])) exits = 1;
            }
            if (!exits) {
                rc = 2;
                goto done;
            }
            if (size <= dense_max) {
                for (i32 q = 0; q < size; q++) loc[stk[base + q]] = q;
                memset(A, 0, sizeof(double) * (size_t)size * (size_t)size);
                for (i32 q = 0; q < size; q++) {
                    const i32 st = stk[base + q];
                    const i32 *sq = succ + (i64)st * nk;
                    A[(i64)q * size + q] = 1.0;
                    rhs[q] = cost[st];
                    for (i32 k = 0; k < nk; k++) {
                        const i32 t = sq[k];
                        if (MEMBER(t)) A[(i64)q * size + loc[t]] -= prob[k];
                        else rhs[q] += prob[k] * xv[t];
                    }
                }
                if (dense_solve(size, A, rhs)) {
                    rc = 2;
                    goto done;
                }
                for (i32 q = 0; q < size; q++) xv[stk[base + q]] = rhs[q];
            } else {
                for (i32 q = base; q < sp; q++)
                    if (!isfinite(xv[stk[q]])) xv[stk[q]] = 0.0;
                int converged = 0;
                for (i64 sweep = 0; !converged; sweep++) {
                    if (work > max_work) {
                        rc = 3;
                        goto done;
                    }
                    work += size;
                    stats[2]++;
                    double dmax = 0.0;
                    for (i32 q0 = 0; q0 < size; q0++) {
                        const i32 q = (sweep & 1) ? base + q0 : sp - 1 - q0;
                        const i32 st = stk[q];
                        const i32 *sq = succ + (i64)st * nk;
                        double pself = 0.0, acc = cost[st];
                        for (i32 k = 0; k < nk; k++) {
                            if (sq[k] == st) pself += prob[k];
                            else acc += prob[k] * xv[sq[k]];
                        }
                        const double xn = acc / (1.0 - pself);
                        const double d = fabs(xn - xv[st]) * (1.0 - pself);
                        if (d > dmax) dmax = d;
                        xv[st] = xn;
                    }
                    if (dmax < 0.25 * tol) {
                        double r = 0.0;
                        for (i32 q = base; q < sp; q++) {
                            const i32 st = stk[q];
                            const i32 *sq = succ + (i64)st * nk;
                            double acc = cost[st] - xv[st];
                            for (i32 k = 0; k < nk; k++) acc += prob[k] * xv[sq[k]];
                            if (fabs(acc) > r) r = fabs(acc);
                        }
                        converged = r < 0.5 * tol;
                    }
                }
            }
#undef MEMBER
            for (i32 q = base; q < sp; q++) nd[stk[q]].index = DONE;
            sp = base;
        }
    }
    {
        double r = 0.0, sum = 0.0;
        int bad = 0;
        for (i32 s = 0; s < N; s++) {
            if (!active[s]) {
                x[s] = 0.0;
                continue;
            }
            const i32 *sq = succ + (i64)s * nk;
            const double xs = xv[s];
            double acc = cost[s] - xs;
            for (i32 k = 0; k < nk; k++) acc += prob[k] * xv[sq[k]];
            acc = fabs(acc);
            if (!(acc <= r)) r = acc; /* NaN propagates */
            if (!(xs > 0.0 && xs < INFINITY)) bad = 1;
            sum += xs;
            x[s] = xs;
        }
        out[0] = r;
        out[1] = sum;
        stats[3] = bad;
    }
    rc = 0;
done:
    free(succ);
    free(nd);
    free(cs);
    free(stk);
    free(loc);
    free(xv);
    free(A);
    free(rhs);
    return rc;
}

/* ------------------------------------------------------------------------------------ */
/* Policy improvement with the tie rule.                                                 */
/* ------------------------------------------------------------------------------------ */

/*
 * Policy improvement: greedy_rows on J (NaN taken as 0) plus the stage cost
 * (iterate._Improver). Returns the number of changed controls, -1 when out of memory.
 */
HOT i64 amk_improve(i32 N, i32 n_x, i32 n_c, i32 n_u, i32 nk, const i32 *X, const i32 *vnext,
                    const i32 *cidx, const double *prob, const double *cost, const u8 *active,
                    const u8 *safe, i32 all_safe, const i32 *pref, const double *J,
                    double rtol, i32 *policy, double *qmin)
{
    double *Jz = malloc(sizeof(double) * (size_t)(N ? N : 1));
    if (!Jz) return -1;
    for (i32 s = 0; s < N; s++) Jz[s] = J[s] == J[s] ? J[s] : 0.0;
    i64 changed = greedy_rows(N, n_x, n_c, n_u, nk, X, vnext, cidx, prob, cost, active, safe,
                              all_safe, pref, Jz, NULL, rtol, policy, qmin);
    free(Jz);
    return changed;
}

/* ------------------------------------------------------------------------------------ */
/* The policy-iteration loop.                                                            */
/* ------------------------------------------------------------------------------------ */

/*
 * Policy iteration from `policy` (int32 [N], in/out): evaluate (amk_evaluate), record the
 * mean of x over the active states and the number of changed controls, improve
 * (greedy_rows on x, which is 0 outside the active set), until no control changes or
 * max_iter evaluations have run. x [N] (in: warm start; out: the last evaluation),
 * trace_mean / trace_changed [max_iter], *iters: the iterations recorded.
 *
 * Returns 0 when the policy is stable (policy: the evaluated, optimal one), 4 when
 * max_iter ran out (policy: the last improved one, not evaluated), 3 when an evaluation
 * did not reach tol (policy: the one to evaluate, iterations before it recorded; the
 * caller evaluates it another way and carries on), 1 / 2 an improper policy, -1 out of
 * memory. out [2] = {residual, sum} and stats [4] of the last evaluation.
 */
int amk_policy_iteration(i32 N, i32 n_x, i32 n_c, i32 n_u, i32 nk, const i32 *X,
                         const i32 *vnext, const i32 *cidx, const double *prob,
                         const double *cost, const u8 *active, const u8 *term,
                         const u8 *safe, i32 all_safe, const i32 *pref, i32 dense_max,
                         double tol, double rtol, i64 max_work, i32 max_iter, i32 *policy,
                         double *x, double *trace_mean, i64 *trace_changed, i32 *iters,
                         double *out, i64 *stats)
{
    i64 n_act = 0;
    for (i32 s = 0; s < N; s++) n_act += active[s];
    double *qmin = malloc(sizeof(double) * (size_t)(N ? N : 1));
    if (!qmin) return -1;
    int rc = 4;
    *iters = 0;
    for (i32 it = 0; it < max_iter; it++) {
        int ev = amk_evaluate(N, n_x, n_c, nk, X, vnext, cidx, prob, cost, active, term,
                              policy, x, dense_max, tol, max_work, out, stats);
        if (ev == 0 && !(out[0] < tol)) ev = 3;
        if (ev == 0 && stats[3]) ev = 5;
        if (ev) {
            rc = ev;
            break;
        }
        i64 changed = greedy_rows(N, n_x, n_c, n_u, nk, X, vnext, cidx, prob, cost, active,
                                  safe, all_safe, pref, x, NULL, rtol, policy, qmin);
        if (changed < 0) {
            rc = -1;
            break;
        }
        trace_mean[it] = n_act ? out[1] / (double)n_act : 0.0;
        trace_changed[it] = changed;
        *iters = it + 1;
        if (!changed) {
            rc = 0;
            break;
        }
    }
    free(qmin);
    return rc;
}

/* The SHA-256 of this file at build time (setup.py), checked against the source. */
#ifndef AMK_SOURCE_SHA256
#define AMK_SOURCE_SHA256 "unknown"
#endif
const char *amk_source_sha256(void) { return AMK_SOURCE_SHA256; }

/* ------------------------------------------------------------------------------------ */
/* Module init: the shared object is loaded with ctypes; it has no Python-level API.     */
/* ------------------------------------------------------------------------------------ */

static struct PyModuleDef kernels_module = {
    PyModuleDef_HEAD_INIT, "_kernels",
    "Compiled solver kernels; loaded through ctypes by assistme_study.solver._fast.", -1,
    NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__kernels(void) { return PyModule_Create(&kernels_module); }
