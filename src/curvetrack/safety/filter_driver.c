/* The safety filter's compiled driver (curvetrack safety/filter.py): for N robots in dim = 2
 * or 3 dimensions, find each robot's neighbours within range, build one barrier constraint per
 * neighbour (the nearest `cap`) and the box bounds, and solve each robot's QP
 *
 *     min |u - u0|^2   s.t.   a_k . u <= b_k  (neighbours),   -bound <= u_c <= bound  (box)
 *
 * Nothing physical is written here: the constraint of one neighbour, (a, b) from the relative
 * position and velocity, is the CasADi-generated function `barrier_row` (safety/barrier.py).
 *
 *   barrier_row(dp (dim), dv (dim), vi (dim), prm (3)) -> a (dim), b (1)
 *
 * Neighbours: a hash grid of cells of the range's size (linear in N at fixed density).
 * QP: the exact solution by active sets of at most dim constraints, in order of size: the first
 * whose projection u = u0 - G_S' lambda has lambda >= 0 and satisfies every constraint is the
 * optimum (the KKT conditions of a strictly convex problem); a set of dim rows gives its vertex
 * directly (vertex_solve: nearly parallel rows, a robot squeezed between two neighbours, stay
 * accurate). None: the problem is infeasible.
 *
 * Extra rows (the obstacles': safety/barrier.py obstacle_rows) come in as ea (N, E, dim), eb (N, E)
 * with ecount (N,) of them valid per robot (E = 0: none).
 *
 * status (N): 0 u = u0 (no constraint active), 1 changed, 2 infeasible (u = u0, the caller
 * applies its fallback), 3 a non-finite input or constraint (likewise). counts (N): the
 * constraints from neighbours. Returns 0, or -1 if memory ran out.
 *
 * sampled != 0 (the "stopping" barrier, held for a sub-step): after the QP, the generated
 *
 *   barrier_step(dp (dim), dv (dim), vi (dim), ui (dim), prm (4)) -> lambda (1), brake (dim)
 *
 * gives, per neighbour, the largest lambda in [0, 1] for which brake + lambda (u - brake) keeps
 * that pair's condition exactly over the sub-step; the command becomes brake + min lambda (u -
 * brake) (status 1 where min lambda < 1). */
#include "kernel.h"
CT_GENERATED(barrier_row)
CT_GENERATED(barrier_step)

#define CT_MAX_ROWS 200
#define CT_MAX_EXTRA 64 /* obstacle rows per robot */

static unsigned long long cell_hash(const long long* c, int dim) {
    unsigned long long h = 1469598103934665603ULL;
    for (int k = 0; k < dim; ++k) h = (h ^ (unsigned long long)c[k]) * 1099511628211ULL;
    return h;
}

/* Solve the small system (G_S G_S') lambda = r for |S| = s <= 3 rows of G (dim columns):
 * returns 0 if singular. */
static int gram_solve(const double* G, const int* S, int s, int dim, const double* r, double* lambda) {
    double M[9];
    for (int i = 0; i < s; ++i)
        for (int j = 0; j < s; ++j) {
            double acc = 0.0;
            for (int c = 0; c < dim; ++c) acc += G[S[i] * dim + c] * G[S[j] * dim + c];
            M[i * s + j] = acc;
        }
    double scale = 0.0;
    for (int i = 0; i < s; ++i) scale = fmax(scale, M[i * s + i]);
    const double tiny = 1e-12 * (scale > 0 ? scale : 1.0);
    if (s == 1) {
        if (!(M[0] > tiny)) return 0;
        lambda[0] = r[0] / M[0];
        return 1;
    }
    /* singular: relative to the rows' own lengths (det / prod |g_i|^2 is the squared sine of their
     * angle), so that rows of very different sizes (a robot at rest and one moving) are not taken
     * for parallel */
    double lengths = 1.0;
    for (int i = 0; i < s; ++i) lengths *= M[i * s + i];
    if (s == 2) {
        const double det = M[0] * M[3] - M[1] * M[2];
        if (!(fabs(det) > 1e-12 * lengths)) return 0;
        lambda[0] = (r[0] * M[3] - M[1] * r[1]) / det;
        lambda[1] = (M[0] * r[1] - M[2] * r[0]) / det;
        return 1;
    }
    /* s == 3: Cramer's rule */
    const double det = M[0] * (M[4] * M[8] - M[5] * M[7]) - M[1] * (M[3] * M[8] - M[5] * M[6]) +
                       M[2] * (M[3] * M[7] - M[4] * M[6]);
    if (!(fabs(det) > 1e-12 * lengths)) return 0;
    for (int c = 0; c < 3; ++c) {
        double A[9];
        memcpy(A, M, sizeof A);
        for (int i = 0; i < 3; ++i) A[i * 3 + c] = r[i];
        lambda[c] = (A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) +
                     A[2] * (A[3] * A[7] - A[4] * A[6])) / det;
    }
    return 1;
}

/* A full active set (s = dim rows): the candidate is the vertex G_S u = h_S itself, solved on the
 * rows (condition 1 / sin of their angle) rather than through G_S G_S' (its square), and the
 * multipliers from G_S' lambda = u0 - u. Returns 0 if singular. */
static int vertex_solve(const double* G, const int* S, int dim, const double* h, const double* u0, double* u,
                        double* lambda) {
    double A[9], b[3], lengths = 1.0;
    for (int i = 0; i < dim; ++i) {
        double norm = 0.0;
        for (int c = 0; c < dim; ++c) { A[i * dim + c] = G[S[i] * dim + c]; norm += A[i * dim + c] * A[i * dim + c]; }
        lengths *= sqrt(norm);
        b[i] = h[S[i]];
    }
    double det, inv[9];
    if (dim == 2) {
        det = A[0] * A[3] - A[1] * A[2];
        if (!(fabs(det) > 1e-9 * lengths)) return 0;
        inv[0] = A[3] / det; inv[1] = -A[1] / det; inv[2] = -A[2] / det; inv[3] = A[0] / det;
    } else {
        det = A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6]) + A[2] * (A[3] * A[7] - A[4] * A[6]);
        if (!(fabs(det) > 1e-9 * lengths)) return 0;
        inv[0] = (A[4] * A[8] - A[5] * A[7]) / det; inv[1] = (A[2] * A[7] - A[1] * A[8]) / det;
        inv[2] = (A[1] * A[5] - A[2] * A[4]) / det; inv[3] = (A[5] * A[6] - A[3] * A[8]) / det;
        inv[4] = (A[0] * A[8] - A[2] * A[6]) / det; inv[5] = (A[2] * A[3] - A[0] * A[5]) / det;
        inv[6] = (A[3] * A[7] - A[4] * A[6]) / det; inv[7] = (A[1] * A[6] - A[0] * A[7]) / det;
        inv[8] = (A[0] * A[4] - A[1] * A[3]) / det;
    }
    for (int c = 0; c < dim; ++c) {
        u[c] = 0.0;
        for (int i = 0; i < dim; ++i) u[c] += inv[c * dim + i] * b[i];
    }
    for (int i = 0; i < dim; ++i) { /* lambda = A^-T (u0 - u) */
        lambda[i] = 0.0;
        for (int c = 0; c < dim; ++c) lambda[i] += inv[c * dim + i] * (u0[c] - u[c]);
    }
    return 1;
}

static int feasible(const double* G, const double* h, int K, int dim, const double* u, double tol) {
    for (int k = 0; k < K; ++k) {
        double acc = 0.0;
        for (int c = 0; c < dim; ++c) acc += G[k * dim + c] * u[c];
        if (acc > h[k] + tol * (1.0 + fabs(h[k]))) return 0;
    }
    return 1;
}

/* The QP of one robot: G (K, dim), h (K); u (dim) in: u0, out: the solution. 1 if solved. */
static int solve_qp(const double* G, const double* h, int K, int dim, double* u) {
    const double tol = 1e-9;
    double u0[3], cand[3], lambda[3], r[3];
    memcpy(u0, u, sizeof(double) * dim);
    if (feasible(G, h, K, dim, u0, tol)) return 1;
    int S[3];
    for (int s = 1; s <= dim && s <= K; ++s) {
        /* every subset S of size s, in lexicographic order */
        for (int i = 0; i < s; ++i) S[i] = i;
        for (;;) {
            for (int i = 0; i < s; ++i) {
                double acc = 0.0;
                for (int c = 0; c < dim; ++c) acc += G[S[i] * dim + c] * u0[c];
                r[i] = acc - h[S[i]];
            }
            const int solved = s == dim ? vertex_solve(G, S, dim, h, u0, cand, lambda)
                                        : gram_solve(G, S, s, dim, r, lambda);
            if (solved) {
                int ok = 1;
                for (int i = 0; i < s; ++i) ok &= lambda[i] >= -1e-12;
                if (ok) {
                    if (s < dim)
                        for (int c = 0; c < dim; ++c) {
                            cand[c] = u0[c];
                            for (int i = 0; i < s; ++i) cand[c] -= G[S[i] * dim + c] * lambda[i];
                        }
                    if (feasible(G, h, K, dim, cand, tol)) {
                        memcpy(u, cand, sizeof(double) * dim);
                        return 1;
                    }
                }
            }
            int i = s - 1;
            while (i >= 0 && S[i] == K - s + i) --i;
            if (i < 0) break;
            ++S[i];
            for (int j = i + 1; j < s; ++j) S[j] = S[j - 1] + 1;
        }
    }
    return 0;
}

int ct_safety_filter(int N, int dim, const double* p, const double* v, const double* u0, const double* prm,
                     double range, double bound, int cap, int threads, double* u, int* status, int* counts,
                     int E, const double* ea, const double* eb, const int* ecount, int sampled) {
    if (N <= 0) return 0;
    if (E > CT_MAX_EXTRA) E = CT_MAX_EXTRA;
    if (cap > CT_MAX_ROWS - 6 - E) cap = CT_MAX_ROWS - 6 - E;
    /* the grid: cell coordinates per robot, robots sorted by bucket */
    size_t buckets = 1;
    while (buckets < 2 * (size_t)N) buckets <<= 1;
    long long* cell = malloc(sizeof(long long) * (size_t)N * 3);
    size_t* start = calloc(buckets + 1, sizeof(size_t));
    int* order = malloc(sizeof(int) * (size_t)N);
    size_t* bucket_of = malloc(sizeof(size_t) * (size_t)N);
    if (!cell || !start || !order || !bucket_of) {
        free(cell); free(start); free(order); free(bucket_of);
        return -1;
    }
    for (int i = 0; i < N; ++i) {
        for (int c = 0; c < 3; ++c) {
            const double x = c < dim ? p[(size_t)i * dim + c] / range : 0.0;
            cell[(size_t)i * 3 + c] = isfinite(x) ? (long long)floor(fmax(fmin(x, 1e15), -1e15)) : 0;
        }
        bucket_of[i] = cell_hash(cell + (size_t)i * 3, 3) & (buckets - 1);
        start[bucket_of[i] + 1]++;
    }
    for (size_t b = 0; b < buckets; ++b) start[b + 1] += start[b];
    {
        size_t* fill = malloc(sizeof(size_t) * buckets);
        if (!fill) { free(cell); free(start); free(order); free(bucket_of); return -1; }
        memcpy(fill, start, sizeof(size_t) * buckets);
        for (int i = 0; i < N; ++i) order[fill[bucket_of[i]]++] = i;
        free(fill);
    }
    casadi_int sa, sr, siw, sw, sa2, sr2, siw2, sw2;
    barrier_row_work(&sa, &sr, &siw, &sw);
    barrier_step_work(&sa2, &sr2, &siw2, &sw2);
    if (siw2 > siw) siw = siw2;
    if (sw2 > sw) sw = sw2;
    const int nthreads = threads >= 1 ? threads : 1;
    int failed = 0;
#ifdef _OPENMP
#pragma omp parallel num_threads(nthreads) if (nthreads > 1 && N >= 64 * nthreads) reduction(| : failed)
#endif
    {
        casadi_int* iw = malloc(sizeof(casadi_int) * (size_t)(siw + 1));
        double* w = malloc(sizeof(double) * (size_t)(sw + 1));
        int* near = malloc(sizeof(int) * (size_t)N);
        double* dist = malloc(sizeof(double) * (size_t)N);
        if (!iw || !w || !near || !dist) failed = 1;
#ifdef _OPENMP
#pragma omp for schedule(static)
#endif
        for (int i = 0; i < N; ++i) {
            if (failed) continue;
            const double* pi = p + (size_t)i * dim;
            double* ui = u + (size_t)i * dim;
            memcpy(ui, u0 + (size_t)i * dim, sizeof(double) * dim);
            status[i] = 0;
            counts[i] = 0;
            int finite = 1;
            for (int c = 0; c < dim; ++c) finite &= isfinite(pi[c]) && isfinite(ui[c]) && (!v || isfinite(v[(size_t)i * dim + c]));
            if (!finite) { status[i] = 3; continue; }
            /* neighbours within range, from the 3^dim cells around */
            int found = 0;
            const long long* ci = cell + (size_t)i * 3;
            for (int ox = -1; ox <= 1; ++ox)
                for (int oy = -1; oy <= 1; ++oy)
                    for (int oz = (dim == 3 ? -1 : 0); oz <= (dim == 3 ? 1 : 0); ++oz) {
                        long long c[3] = {ci[0] + ox, ci[1] + oy, ci[2] + oz};
                        const size_t b = cell_hash(c, 3) & (buckets - 1);
                        for (size_t q = start[b]; q < start[b + 1]; ++q) {
                            const int j = order[q];
                            const long long* cj = cell + (size_t)j * 3;
                            if (j == i || cj[0] != c[0] || cj[1] != c[1] || cj[2] != c[2]) continue;
                            double d2 = 0.0;
                            for (int k = 0; k < dim; ++k) {
                                const double e = pi[k] - p[(size_t)j * dim + k];
                                d2 += e * e;
                            }
                            if (d2 <= range * range) { near[found] = j; dist[found] = d2; ++found; }
                        }
                    }
            /* the nearest cap (ties by index), in order */
            const int keep = found < cap ? found : cap;
            for (int a = 0; a < keep; ++a) {
                int best = a;
                for (int b2 = a + 1; b2 < found; ++b2)
                    if (dist[b2] < dist[best] || (dist[b2] == dist[best] && near[b2] < near[best])) best = b2;
                const int tj = near[a]; near[a] = near[best]; near[best] = tj;
                const double td = dist[a]; dist[a] = dist[best]; dist[best] = td;
            }
            double G[CT_MAX_ROWS * 3], h[CT_MAX_ROWS];
            int K = 0;
            for (int a = 0; a < keep; ++a) {
                const int j = near[a];
                double dp[3], dv[3] = {0.0, 0.0, 0.0}, vi[3] = {0.0, 0.0, 0.0}, b;
                for (int k = 0; k < dim; ++k) {
                    dp[k] = pi[k] - p[(size_t)j * dim + k];
                    if (v) {
                        vi[k] = v[(size_t)i * dim + k];
                        dv[k] = vi[k] - v[(size_t)j * dim + k];
                    }
                }
                const double* arg[4] = {dp, dv, vi, prm};
                double* res[2] = {G + K * dim, &b};
                barrier_row(arg, res, iw, w, 0);
                int ok = isfinite(b);
                for (int k = 0; k < dim; ++k) ok &= isfinite(G[K * dim + k]);
                if (!ok) { finite = 0; break; }
                h[K++] = b;
            }
            counts[i] = keep;
            if (!finite) { status[i] = 3; continue; }
            const int extra = E > 0 ? (ecount[i] < E ? ecount[i] : E) : 0;
            for (int e = 0; e < extra; ++e) {
                const double* row = ea + ((size_t)i * E + e) * dim;
                int ok = isfinite(eb[(size_t)i * E + e]);
                for (int k = 0; k < dim; ++k) { G[K * dim + k] = row[k]; ok &= isfinite(row[k]); }
                if (!ok) { finite = 0; break; }
                h[K++] = eb[(size_t)i * E + e];
            }
            if (!finite) { status[i] = 3; continue; }
            for (int c = 0; c < dim; ++c) {
                for (int k = 0; k < dim; ++k) { G[K * dim + k] = (k == c); G[(K + 1) * dim + k] = -(k == c); }
                h[K] = bound;
                h[K + 1] = bound;
                K += 2;
            }
            double sol[3];
            memcpy(sol, ui, sizeof(double) * dim);
            if (!solve_qp(G, h, K, dim, sol)) { status[i] = 2; continue; }
            if (sampled && v) {
                double lowest = 1.0, brake[3] = {0.0, 0.0, 0.0};
                for (int a = 0; a < keep; ++a) {
                    const int j = near[a];
                    double dp[3], dv[3], vi[3], lam, br[3];
                    for (int k = 0; k < dim; ++k) {
                        dp[k] = pi[k] - p[(size_t)j * dim + k];
                        vi[k] = v[(size_t)i * dim + k];
                        dv[k] = vi[k] - v[(size_t)j * dim + k];
                    }
                    const double* arg[5] = {dp, dv, vi, sol, prm};
                    double* res[2] = {&lam, br};
                    barrier_step(arg, res, iw, w, 0);
                    if (!isfinite(lam)) lam = 0.0;
                    if (lam < lowest) lowest = lam;
                    memcpy(brake, br, sizeof(double) * dim);
                }
                if (lowest < 1.0)
                    for (int c = 0; c < dim; ++c) sol[c] = brake[c] + lowest * (sol[c] - brake[c]);
            }
            int changed = 0;
            for (int c = 0; c < dim; ++c) changed |= sol[c] != ui[c];
            memcpy(ui, sol, sizeof(double) * dim);
            status[i] = changed;
        }
        free(iw); free(w); free(near); free(dist);
    }
    free(cell); free(start); free(order); free(bucket_of);
    return failed ? -1 : 0;
}
