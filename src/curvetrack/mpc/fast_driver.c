/* Batched projected-Newton solver for the parameterized OCPs of Ch. 4 (curvetrack "fast" backend).
 *
 * Compiled together with CasADi-generated C for one closed-loop model (curve, law, dynamics):
 *   ct_f(x, theta)      -> f                       the state derivative x' = f(x, theta)
 *   ct_fstep(x, theta, J, S) -> [f, J', S']   the sensitivities' rates (fast.py _model_functions):
 *       J = dx/dtheta (d, 2), S = d2x/dtheta_a dtheta_b (d, 3) for ab = 00, 01, 11, row-major
 * Everything else (the Euler rollout of x, J and S, the cost,
 * its gradient and Hessian, the box-constrained Newton iteration) is here.
 *
 * A problem has m robots r = 0..m-1, each with its own theta_r (2,), initial state x0_r (d,),
 * Euler rollout over K steps and position p_r,k (the first two state components). Its cost is
 *
 *   F(theta) = c + sum_r sum_a (qa_ra theta_ra^2 + qb_ra theta_ra)
 *                + sum_pairs w_p sum_{k = ks}^{ke - 1} phi(|p_i,k - p_j,k|^2)
 *
 * with phi(D) = cexp exp(-zeta D) (scheme 0) or max(cset - D, 0)^2 (scheme 1). The local
 * problem (4.9) and the central problem (5.8) are both of this form (see fast.py).
 *
 * Obstacles (mpc/costs.py ObstacleTerms): O convex cores (V_o vertices about a centre that moves
 * over the horizon, c_o,k); D_r,o,k the squared distance from p_r,k to core o at c_o,k (0 inside),
 * its gradient and Hessian from the closest point (an edge's interior: 2 n n'; a vertex: 2 I).
 * "cost" mode adds  sum_r sum_o w_r,o eta dt sum_k phi_o(D_r,o,k)  with phi_o(D) =
 * exp(-zeta (D - T_o)) or max(T_o - D, 0)^2 (T_o per obstacle); "constraint" mode solves
 * min F s.t. D_r,o,k >= T_o (k = 1..K, where w_r,o != 0) by an augmented Lagrangian: the inner
 * problem adds mu/2 max(0, lambda/mu + T_o - D)^2 per term and is this same projected Newton;
 * lambda <- max(0, lambda + mu (T_o - D)), mu x 10 when the worst violation did not fall to a
 * quarter; done when the inner solve converged and the worst violation is at most ctol. A term whose
 * robot is farther from the obstacle's centre than sqrt(T_o) plus the core's extent is exactly 0 in the
 * set-based and constraint forms (with a zero multiplier) and is skipped.
 *
 * Method: projected Newton with an epsilon-active set on the box (Bertsekas 1982), exact
 * Hessian of the free variables, modified Cholesky (diagonal shift) when it is not positive
 * definite, Armijo backtracking along the projection arc. Converged when the projected
 * gradient |x - P(x - g)|_inf <= tol, or after a full Newton step (no shift, no bound reached)
 * of length <= step_tol.
 */
#include "kernel.h"
CT_GENERATED(ct_f)
CT_GENERATED(ct_fstep)
#ifdef CT_DEBUG
#include <stdio.h>
#endif

#ifndef CT_STATE_DIM
#error "CT_STATE_DIM (the model's state dimension) is defined by fast.py"
#endif

enum { CT_CONVERGED = 0, CT_MAX_ITER = 1, CT_LINE_SEARCH = 2, CT_NON_FINITE = 3, CT_ALLOC = 4, CT_INFEASIBLE = 5 };

typedef struct {
    int m, M, d, K, ks, ke, scheme, P; /* m: robots of the current instance, M: the batch's stride */
    double dt, zeta, cexp, cset;
    const double *x0, *qa, *qb, *pw;
    const int* pairs;
    double qc;
    /* rollout storage: positions (m, K+1, 2), J (m, K+1, 2, 2), S (m, K+1, 2, 3) */
    double *pos, *jac, *sec;
    /* model work */
    double *f, *fd;
    casadi_int* iw;
    double* w;
    /* state buffers (d), (d*2), (d*3) x 2 */
    double *x, *J, *S, *xn, *Jn, *Sn;
    /* obstacles: count, vertex stride, mode (0 none, 1 cost, 2 constraint), scheme, steps [k0, k1) */
    int O, V, omode, oscheme, ok0, ok1;
    const int* onv;        /* (O,) vertices of each core */
    const double* overt;   /* (O, V, 2) about the centre */
    const double* othr;    /* (O,) T_o */
    const double* ocen;    /* this instance's centres (O, K+1, 2) */
    const double* ow;      /* this instance's weights (M, O): 0 = not known */
    double oeta, ozeta, mu, mu0, ctol;
    double* lam;           /* (M, O, K+1) the augmented Lagrangian's multipliers */
} Ctx;

static int work_size(casadi_int* iw, casadi_int* w) {
    casadi_int a, r, i1, w1, i2, w2;
    ct_f_work(&a, &r, &i1, &w1);
    ct_fstep_work(&a, &r, &i2, &w2);
    *iw = i1 > i2 ? i1 : i2;
    *w = w1 > w2 ? w1 : w2;
    return 0;
}

/* Euler rollout of robot r with theta th; with sens, also dp/dth and d2p/dth2. */
static void rollout(Ctx* c, int r, const double* th, int sens) {
    enum { d = CT_STATE_DIM }; /* fixed at compile time (fast.py): the loops below unrolled */
    const int K = c->K;
    double* pos = c->pos + (size_t)r * (K + 1) * 2;
    double* jac = c->jac + (size_t)r * (K + 1) * 4;
    double* sec = c->sec + (size_t)r * (K + 1) * 6;
    /* c->x carries the displacement from x0, and pos the positions' displacements: a robot
     * hundreds of metres from the origin would round its absolute position to ~1e-13 m at every
     * step, and its pair distances with it, coarser than the cost's last Newton steps. */
    const double* start = c->x0 + (size_t)r * d;
    double state[d];
    memset(c->x, 0, sizeof(double) * d);
    memset(c->J, 0, sizeof(double) * d * 2);
    memset(c->S, 0, sizeof(double) * d * 3);
    for (int k = 0;; ++k) {
        pos[2 * k] = c->x[0];
        pos[2 * k + 1] = c->x[1];
        if (sens) {
            for (int i = 0; i < 2; ++i) {
                for (int a = 0; a < 2; ++a) jac[4 * k + 2 * i + a] = c->J[2 * i + a];
                for (int s = 0; s < 3; ++s) sec[6 * k + 3 * i + s] = c->S[3 * i + s];
            }
        }
        if (k == K) break;
        for (int i = 0; i < d; ++i) state[i] = start[i] + c->x[i];
        const double* arg[2] = {state, th};
        if (!sens) {
            double* res[1] = {c->f};
            ct_f(arg, res, c->iw, c->w, 0);
            for (int i = 0; i < d; ++i) c->x[i] += c->dt * c->f[i];
            continue;
        }
        const double* sarg[4] = {state, th, c->J, c->S};
        double* res[1] = {c->fd};
        ct_fstep(sarg, res, c->iw, c->w, 0);
        const double *f = c->fd, *Jdot = f + d, *Sdot = Jdot + 2 * d;
        for (int i = 0; i < d; ++i) c->xn[i] = c->x[i] + c->dt * f[i];
        for (int e = 0; e < 2 * d; ++e) c->Jn[e] = c->J[e] + c->dt * Jdot[e];
        for (int e = 0; e < 3 * d; ++e) c->Sn[e] = c->S[e] + c->dt * Sdot[e];
        double* t;
        t = c->x; c->x = c->xn; c->xn = t;
        t = c->J; c->J = c->Jn; c->Jn = t;
        t = c->S; c->S = c->Sn; c->Sn = t;
    }
}

static inline void penalty(const Ctx* c, double D, double* phi, double* d1, double* d2) {
    if (c->scheme == 0) {
        const double e = c->cexp * exp(-c->zeta * D);
        *phi = e; *d1 = -c->zeta * e; *d2 = c->zeta * c->zeta * e;
    } else {
        const double u = c->cset - D;
        if (u > 0) { *phi = u * u; *d1 = -2 * u; *d2 = 2; }
        else { *phi = 0; *d1 = 0; *d2 = 0; }
    }
}

/* Squared distance D from (px, py) to core o centred at cen, its gradient gD (2) and Hessian HD
 * (2x2, row-major) in the position; 0 inside the core (obstacles/geometry.py core_distance). */
static double core_distance(const Ctx* c, int o, const double* cen, double px, double py, double* gD, double* HD) {
    const int nv = c->onv[o];
    const double* v = c->overt + (size_t)o * c->V * 2;
    const double rx = px - cen[0], ry = py - cen[1];
    if (nv == 1) {
        const double dx = rx - v[0], dy = ry - v[1];
        gD[0] = 2 * dx; gD[1] = 2 * dy;
        HD[0] = 2; HD[1] = 0; HD[2] = 0; HD[3] = 2;
        return dx * dx + dy * dy;
    }
    double best = INFINITY, bx = 0, by = 0, nx = 0, ny = 0;
    int inside = 1, interior = 0;
    for (int e = 0; e < nv; ++e) {
        const double ax = v[2 * e], ay = v[2 * e + 1];
        const int f = e + 1 < nv ? e + 1 : 0;
        const double ex = v[2 * f] - ax, ey = v[2 * f + 1] - ay;
        const double relx = rx - ax, rely = ry - ay;
        const double len2 = ex * ex + ey * ey;
        double t = (relx * ex + rely * ey) / len2;
        t = t < 0 ? 0 : (t > 1 ? 1 : t);
        const double dx = relx - t * ex, dy = rely - t * ey, d2 = dx * dx + dy * dy;
        if (ex * rely - ey * relx < 0) inside = 0;
        if (d2 < best) {
            best = d2; bx = dx; by = dy;
            interior = t > 0 && t < 1;
            const double len = sqrt(len2);
            nx = ey / len; ny = -ex / len;
        }
    }
    if (inside) {
        gD[0] = gD[1] = 0; HD[0] = HD[1] = HD[2] = HD[3] = 0;
        return 0.0;
    }
    gD[0] = 2 * bx; gD[1] = 2 * by;
    if (interior) { HD[0] = 2 * nx * nx; HD[1] = HD[2] = 2 * nx * ny; HD[3] = 2 * ny * ny; }
    else { HD[0] = 2; HD[1] = 0; HD[2] = 0; HD[3] = 2; }
    return best;
}

/* The obstacles' terms at the rolled-out positions (c->pos; with sens, c->jac and c->sec too),
 * added to F, g, H. With worst != NULL (constraint mode), no derivatives: the worst violation
 * max(0, T - D), and with update the multipliers lambda <- max(0, lambda + mu (T - D)). */
static double obstacle_terms(Ctx* c, int sens, double* g, double* H, double* worst, int update) {
    const int m = c->m, n = 2 * m, K = c->K, O = c->O;
    double F = 0.0;
    for (int r = 0; r < m; ++r)
        for (int o = 0; o < O; ++o) {
            const double w = c->ow[(size_t)r * O + o];
            if (w == 0.0) continue;
            const double thr = c->othr[o];
            const double* pr = c->pos + (size_t)r * (K + 1) * 2; /* displacements from x0_r */
            const double* x0r = c->x0 + (size_t)r * c->d;
            /* The core lies within `extent` of its centre, so D >= (|p - c| - extent)^2: where that
             * already exceeds T, the set-based and the constraint's terms are exactly 0 (with a zero
             * multiplier) and the closest-point search is skipped. */
            double extent = 0.0;
            const double* v = c->overt + (size_t)o * c->V * 2;
            for (int e = 0; e < c->onv[o]; ++e) extent = fmax(extent, hypot(v[2 * e], v[2 * e + 1]));
            const int can_skip = c->omode == 2 || c->oscheme == 1;
            const double reach = sqrt(thr) + extent;
            for (int k = c->ok0; k < c->ok1; ++k) {
                const double* cen = c->ocen + ((size_t)o * (K + 1) + k) * 2;
                double* lam = c->lam + ((size_t)r * O + o) * (K + 1) + k;
                /* the position relative to the core's centre, from the displacement */
                const double ex = (x0r[0] - cen[0]) + pr[2 * k], ey = (x0r[1] - cen[1]) + pr[2 * k + 1];
                if (can_skip && (c->omode != 2 || *lam == 0.0) && ex * ex + ey * ey > reach * reach) continue;
                static const double origin[2] = {0.0, 0.0};
                double gD[2], HD[4];
                const double D = core_distance(c, o, origin, ex, ey, gD, HD);
                if (worst) {
                    const double gap = thr - D;
                    if (gap > *worst) *worst = gap;
                    if (update) { const double next = *lam + c->mu * gap; *lam = next > 0 ? next : 0.0; }
                    continue;
                }
                double phi, d1, d2, W;
                if (c->omode == 2) {
                    const double u = *lam / c->mu + thr - D;
                    if (u > 0) { phi = 0.5 * c->mu * u * u; d1 = -c->mu * u; d2 = c->mu; } else { phi = d1 = d2 = 0; }
                    W = w;
                } else if (c->oscheme == 0) {
                    const double e = exp(-c->ozeta * (D - thr));
                    phi = e; d1 = -c->ozeta * e; d2 = c->ozeta * c->ozeta * e;
                    W = w * c->oeta;
                } else {
                    const double u = thr - D;
                    if (u > 0) { phi = u * u; d1 = -2 * u; d2 = 2; } else { phi = d1 = d2 = 0; }
                    W = w * c->oeta;
                }
                F += W * phi;
                if (!sens || (d1 == 0.0 && d2 == 0.0)) continue;
                const double* J = c->jac + ((size_t)r * (K + 1) + k) * 4; /* [c][a] */
                const double* S = c->sec + ((size_t)r * (K + 1) + k) * 6; /* [c][s] */
                double gr[2];
                for (int a = 0; a < 2; ++a) gr[a] = gD[0] * J[a] + gD[1] * J[2 + a];
                const int off = 2 * r;
                for (int a = 0; a < 2; ++a) {
                    g[off + a] += W * d1 * gr[a];
                    for (int b = 0; b < 2; ++b) {
                        const int s = a + b;
                        double inner = gD[0] * S[s] + gD[1] * S[3 + s];
                        for (int p = 0; p < 2; ++p)
                            for (int q = 0; q < 2; ++q) inner += HD[2 * p + q] * J[2 * p + a] * J[2 * q + b];
                        H[n * (off + a) + off + b] += W * (d2 * gr[a] * gr[b] + d1 * inner);
                    }
                }
            }
        }
    return F;
}

/* Cost at th (2m,); with g, H (2m, 2m) also their exact values. */
static double evaluate(Ctx* c, const double* th, double* g, double* H) {
    const int m = c->m, n = 2 * m, K = c->K, sens = g != NULL;
    /* Roll out only when a term needs the paths: an agent without neighbours or obstacles has a
     * quadratic cost in theta alone. */
    int paths = c->O > 0 && c->omode > 0;
    for (int p = 0; p < c->P && !paths; ++p) paths = c->pw[p] != 0.0;
    if (paths)
        for (int r = 0; r < m; ++r) rollout(c, r, th + 2 * r, sens);
    double F = c->qc;
    if (sens) { memset(g, 0, sizeof(double) * n); memset(H, 0, sizeof(double) * n * n); }
    for (int v = 0; v < n; ++v) {
        F += c->qa[v] * th[v] * th[v] + c->qb[v] * th[v];
        if (sens) { g[v] = 2 * c->qa[v] * th[v] + c->qb[v]; H[n * v + v] = 2 * c->qa[v]; }
    }
    for (int p = 0; p < c->P; ++p) {
        const double wp = c->pw[p];
        if (wp == 0.0) continue;
        const int ri = c->pairs[2 * p], rj = c->pairs[2 * p + 1];
        const double* pi = c->pos + (size_t)ri * (K + 1) * 2; /* displacements from x0 */
        const double* pj = c->pos + (size_t)rj * (K + 1) * 2;
        const double* xi = c->x0 + (size_t)ri * c->d;
        const double* xj = c->x0 + (size_t)rj * c->d;
        const double gx = xi[0] - xj[0], gy = xi[1] - xj[1];
        for (int k = c->ks; k < c->ke; ++k) {
            const double dx = gx + (pi[2 * k] - pj[2 * k]), dy = gy + (pi[2 * k + 1] - pj[2 * k + 1]);
            double phi, d1, d2;
            penalty(c, dx * dx + dy * dy, &phi, &d1, &d2);
            F += wp * phi;
            if (!sens || (d1 == 0.0 && d2 == 0.0)) continue;
            const double* Ji = c->jac + ((size_t)ri * (K + 1) + k) * 4; /* [c][a] */
            const double* Jj = c->jac + ((size_t)rj * (K + 1) + k) * 4;
            const double* Si = c->sec + ((size_t)ri * (K + 1) + k) * 6; /* [c][s] */
            const double* Sj = c->sec + ((size_t)rj * (K + 1) + k) * 6;
            const double delta[2] = {dx, dy};
            double gi[2], gj[2], Hii[2][2], Hjj[2][2], Hij[2][2];
            for (int a = 0; a < 2; ++a) {
                gi[a] = 2 * (Ji[a] * dx + Ji[2 + a] * dy);
                gj[a] = -2 * (Jj[a] * dx + Jj[2 + a] * dy);
            }
            for (int a = 0; a < 2; ++a)
                for (int b = 0; b < 2; ++b) {
                    const int s = a + b; /* (0,0)->0, (0,1),(1,0)->1, (1,1)->2 */
                    double ii = 0, jj = 0, ij = 0;
                    for (int q = 0; q < 2; ++q) {
                        ii += Ji[2 * q + a] * Ji[2 * q + b] + delta[q] * Si[3 * q + s];
                        jj += Jj[2 * q + a] * Jj[2 * q + b] - delta[q] * Sj[3 * q + s];
                        ij -= Ji[2 * q + a] * Jj[2 * q + b];
                    }
                    Hii[a][b] = 2 * ii; Hjj[a][b] = 2 * jj; Hij[a][b] = 2 * ij;
                }
            const int oi = 2 * ri, oj = 2 * rj;
            for (int a = 0; a < 2; ++a) {
                g[oi + a] += wp * d1 * gi[a];
                g[oj + a] += wp * d1 * gj[a];
                for (int b = 0; b < 2; ++b) {
                    H[n * (oi + a) + oi + b] += wp * (d2 * gi[a] * gi[b] + d1 * Hii[a][b]);
                    H[n * (oj + a) + oj + b] += wp * (d2 * gj[a] * gj[b] + d1 * Hjj[a][b]);
                    const double cross = wp * (d2 * gi[a] * gj[b] + d1 * Hij[a][b]);
                    H[n * (oi + a) + oj + b] += cross;
                    H[n * (oj + b) + oi + a] += cross;
                }
            }
        }
    }
    if (c->O > 0 && c->omode > 0) F += obstacle_terms(c, sens, g, H, NULL, 0);
    return F;
}

/* In-place Cholesky of the k x k matrix A (row-major, stride k); 0 on success. */
static int cholesky(double* A, int k) {
    for (int j = 0; j < k; ++j) {
        double s = A[k * j + j];
        for (int q = 0; q < j; ++q) s -= A[k * j + q] * A[k * j + q];
        if (!(s > 0.0)) return 1;
        const double l = sqrt(s);
        A[k * j + j] = l;
        for (int i = j + 1; i < k; ++i) {
            double t = A[k * i + j];
            for (int q = 0; q < j; ++q) t -= A[k * i + q] * A[k * j + q];
            A[k * i + j] = t / l;
        }
    }
    return 0;
}

static void cholesky_solve(const double* L, int k, double* b) {
    for (int i = 0; i < k; ++i) {
        double s = b[i];
        for (int q = 0; q < i; ++q) s -= L[k * i + q] * b[q];
        b[i] = s / L[k * i + i];
    }
    for (int i = k - 1; i >= 0; --i) {
        double s = b[i];
        for (int q = i + 1; q < k; ++q) s -= L[k * q + i] * b[q];
        b[i] = s / L[k * i + i];
    }
}

static inline double clip(double v, double lo, double hi) { return v < lo ? lo : (v > hi ? hi : v); }

static int solve_one(Ctx* c, const double* th0, const double* lb, const double* ub, double tol, double step_tol, int max_iter,
                     double* th, double* cost, int* iterations) {
    const int n = 2 * c->m;
    double* const block = malloc(sizeof(double) * (2 * (n + n * n) + n * n + 4 * n));
    if (!block) return CT_ALLOC;
    double* g = block;
    double *H = g + n, *gn = H + n * n, *Hn = gn + n, *R = Hn + n * n, *dir = R + n * n, *trial = dir + n,
           *rhs = trial + n;
    int* freev = (int*)(rhs + n);
    for (int v = 0; v < n; ++v) th[v] = clip(th0[v], lb[v], ub[v]);
    double F = evaluate(c, th, g, H);
    int status = CT_MAX_ITER, it;
    for (it = 0; it <= max_iter; ++it) {
        int finite = isfinite(F);
        double pg = 0.0;
        for (int v = 0; v < n; ++v) {
            finite = finite && isfinite(g[v]);
            const double step = fabs(th[v] - clip(th[v] - g[v], lb[v], ub[v]));
            if (step > pg) pg = step;
        }
#ifdef CT_DEBUG
        fprintf(stderr, "it %d F %.15g pg %.3e\n", it, F, pg);
#endif
        if (!finite) { status = CT_NON_FINITE; break; }
        if (pg <= tol) { status = CT_CONVERGED; break; }
        if (it == max_iter) break;
        const double eps = pg < 1e-3 ? pg : 1e-3;
        int k = 0, shifted = 0;
        for (int v = 0; v < n; ++v) {
            const int active = (th[v] <= lb[v] + eps && g[v] > 0) || (th[v] >= ub[v] - eps && g[v] < 0);
            if (!active) freev[k++] = v;
            dir[v] = active ? -g[v] : 0.0;
        }
        if (k > 0) {
            double shift = 0.0, scale = 0.0;
            for (int i = 0; i < k; ++i) scale = fmax(scale, fabs(H[n * freev[i] + freev[i]]));
            scale = fmax(scale, 1e-8);
            for (int attempt = 0;; ++attempt) {
                for (int i = 0; i < k; ++i)
                    for (int j = 0; j < k; ++j) R[k * i + j] = H[n * freev[i] + freev[j]] + (i == j ? shift : 0.0);
                if (!cholesky(R, k)) break;
                shifted = 1;
                shift = shift == 0.0 ? 1e-10 * scale : 10.0 * shift;
                if (attempt > 30) { status = CT_NON_FINITE; goto done; }
            }
            for (int i = 0; i < k; ++i) rhs[i] = -g[freev[i]];
            cholesky_solve(R, k, rhs);
            for (int i = 0; i < k; ++i) dir[freev[i]] = rhs[i];
        }
        double alpha = 1.0, Fn = F, step_norm = 0.0;
        int accepted = 0, clipped = 0;
        for (int v = 0; v < n; ++v) {
            step_norm = fmax(step_norm, fabs(dir[v]));
            clipped = clipped || th[v] + dir[v] < lb[v] || th[v] + dir[v] > ub[v];
        }
        /* A full, unshifted, unclipped Newton step shorter than step_tol: Newton converges
         * quadratically, so the new iterate is within ~step_tol^2 of the solution; take it and stop
         * without the last derivative evaluation. It is taken without the line search: the cost's
         * decrease over such a step (~|g| step_tol) can be below the cost's rounding (robots
         * hundreds of metres from the origin round their pair distances to ~1e-13 m), and a search
         * that cannot see it halves the step again and again (0.8 % of the 100,000-robot bench's
         * solves ran out of iterations so, benchmarks/scale.py). */
        if (!shifted && !clipped && step_norm <= step_tol) {
            for (int v = 0; v < n; ++v) th[v] += dir[v];
            F = evaluate(c, th, NULL, NULL);
            status = isfinite(F) ? CT_CONVERGED : CT_NON_FINITE;
            ++it;
            break;
        }
        for (int ls = 0; ls < 50; ++ls, alpha *= 0.5) {
            double decrease = 0.0;
            for (int v = 0; v < n; ++v) {
                trial[v] = clip(th[v] + alpha * dir[v], lb[v], ub[v]);
                decrease += g[v] * (trial[v] - th[v]);
            }
            /* The full step is usually accepted: its trial is evaluated with the derivatives the
             * next iteration needs (a shorter one's from the plain rollout, which rounds differently
             * from the one with sensitivities, so the test allows a few ulps of |F|). */
            Fn = evaluate(c, trial, ls == 0 ? gn : NULL, ls == 0 ? Hn : NULL);
            if (isfinite(Fn) && Fn <= F + 1e-4 * decrease + 1e-14 * fmax(1.0, fabs(F))) { accepted = 1; break; }
        }
        if (!accepted) { status = CT_LINE_SEARCH; break; }
        memcpy(th, trial, sizeof(double) * n);
        if (alpha == 1.0) {
            double* t = g; g = gn; gn = t;
            t = H; H = Hn; Hn = t;
            F = Fn;
        } else {
            F = evaluate(c, th, g, H);
        }
    }
done:
    *cost = F;
    *iterations = it;
    free(block);
    return status;
}

/* solve_one, or with obstacle constraints (omode 2) the augmented Lagrangian around it (the
 * header); *iterations counts the inner iterations of every round. */
static int solve_instance(Ctx* c, const double* th0, const double* lb, const double* ub, double tol, double step_tol,
                          int max_iter, double* th, double* cost, int* iterations) {
    if (c->O == 0 || c->omode != 2) return solve_one(c, th0, lb, ub, tol, step_tol, max_iter, th, cost, iterations);
    memset(c->lam, 0, sizeof(double) * (size_t)c->m * c->O * (c->K + 1));
    c->mu = c->mu0;
    double previous = INFINITY, worst = INFINITY;
    int status = CT_MAX_ITER, total = 0;
    const double* start = th0;
    for (int round = 0; round < 40; ++round) {
        int its = 0;
        status = solve_one(c, start, lb, ub, tol, step_tol, max_iter, th, cost, &its);
        total += its;
        start = th;
        if (status == CT_NON_FINITE || status == CT_ALLOC) break;
        evaluate(c, th, NULL, NULL); /* the rollout at th */
        worst = 0.0;
        obstacle_terms(c, 0, NULL, NULL, &worst, 0);
        if (worst <= c->ctol && status == CT_CONVERGED) break;
        obstacle_terms(c, 0, NULL, NULL, &(double){0.0}, 1);
        if (worst > 0.25 * previous) c->mu *= 10.0;
        previous = worst;
        if (c->mu > 1e14) break;
    }
    *iterations = total;
    if (status == CT_CONVERGED && !(worst <= c->ctol)) status = CT_INFEASIBLE;
    c->omode = 0; /* the objective itself, without the penalty terms */
    *cost = evaluate(c, th, NULL, NULL);
    c->omode = 2;
    return status;
}

/* Point the context at the obstacles (oints: O, V, mode, scheme, k0, k1; oreal: eta dt, zeta,
 * mu0, ctol, T (O)). */
static void obstacles_setup(Ctx* c, const int* oints, const double* oreal, const int* onv, const double* overt) {
    c->O = oints[0]; c->V = oints[1]; c->omode = oints[2]; c->oscheme = oints[3]; c->ok0 = oints[4]; c->ok1 = oints[5];
    c->oeta = oreal[0]; c->ozeta = oreal[1]; c->mu0 = oreal[2]; c->ctol = oreal[3]; c->othr = oreal + 4;
    c->onv = onv; c->overt = overt; c->ocen = NULL; c->ow = NULL; c->lam = NULL;
}

/* Set up the context of one batch; returns its memory (free() it), NULL on failure. */
static double* setup(Ctx* c, const int* ints, const double* opts, casadi_int** iw) {
    const int m = ints[0], d = ints[1], K = ints[2];
    const size_t multipliers = (size_t)m * (c->O > 0 ? c->O : 0) * (K + 1);
    casadi_int siw, sw;
    work_size(&siw, &sw);
    c->m = m; c->M = m; c->d = d; c->K = K; c->ks = ints[3]; c->ke = ints[4]; c->scheme = ints[5]; c->P = ints[6];
    c->dt = opts[0]; c->zeta = opts[1]; c->cexp = opts[2]; c->cset = opts[3];
    const size_t fd_size = (size_t)6 * d; /* ct_fstep's output: f, J', S' */
    const size_t doubles = (size_t)m * (K + 1) * 12 + d + fd_size + sw + 2 * (d + 2 * d + 3 * d) + multipliers;
    double* mem = malloc(sizeof(double) * doubles);
    *iw = malloc(sizeof(casadi_int) * (siw > 0 ? siw : 1));
    if (!mem || !*iw) { free(mem); free(*iw); *iw = NULL; return NULL; }
    c->pos = mem; c->jac = c->pos + (size_t)m * (K + 1) * 2; c->sec = c->jac + (size_t)m * (K + 1) * 4;
    c->f = c->sec + (size_t)m * (K + 1) * 6; c->fd = c->f + d; c->w = c->fd + fd_size;
    c->x = c->w + sw; c->J = c->x + d; c->S = c->J + 2 * d; c->xn = c->S + 3 * d; c->Jn = c->xn + d; c->Sn = c->Jn + 2 * d;
    c->lam = c->Sn + 3 * d;
    if (multipliers) memset(c->lam, 0, sizeof(double) * multipliers);
    c->mu = c->mu0;
    c->iw = *iw;
    return mem;
}

static void select_obstacles(Ctx* c, int b, const double* ocen, const double* ow) {
    if (c->O == 0) return;
    c->ocen = ocen + (size_t)b * c->O * (c->K + 1) * 2;
    c->ow = ow + (size_t)b * c->M * c->O;
}

static void select_instance(Ctx* c, int b, const int* mb, const double* x0, const double* qa, const double* qb,
                            const double* qc, const int* pairs, const double* pw) {
    const int N = 2 * c->M;
    c->m = mb[b];
    c->x0 = x0 + (size_t)b * c->M * c->d;
    c->qa = qa + (size_t)b * N;
    c->qb = qb + (size_t)b * N;
    c->qc = qc[b];
    c->pairs = pairs + (size_t)b * c->P * 2;
    c->pw = pw + (size_t)b * c->P;
}

/* Solve B instances of up to M robots each (instance b has mb[b]; arrays are strided by M).
 * Per instance: x0 (M, d), qa, qb, lb, ub, theta0 (2M), qc, pairs (P, 2), pair weights (P; 0 = none).
 * opts: dt, zeta, cexp, cset, tol, step_tol. ints: M, d, K, ks, ke, scheme, P, max_iter, threads
 * (instances are shared out among OpenMP threads when there are at least two per thread).
 * Outputs theta (B, 2M) (entries past 2 mb[b] untouched), cost, status, iterations. */
int ct_solve(int B, const int* ints, const double* opts, const int* mb, const double* x0, const double* qa,
             const double* qb, const double* qc, const int* pairs, const double* pw, const double* lb,
             const double* ub, const double* theta0, double* theta, double* cost, int* status, int* iterations,
             const int* oints, const double* oreal, const int* onv, const double* overt, const double* ocen, const double* ow) {
    const size_t N = 2 * (size_t)ints[0];
    const int max_iter = ints[7], threads = ints[8] > 0 ? ints[8] : 1;
    int failed = 0;
#ifdef _OPENMP
#pragma omp parallel num_threads(threads) if (threads > 1 && B >= 2 * threads) reduction(| : failed)
#endif
    {
        Ctx c;
        casadi_int* iw;
        obstacles_setup(&c, oints, oreal, onv, overt);
        double* mem = setup(&c, ints, opts, &iw);
#ifdef _OPENMP
#pragma omp for schedule(dynamic, 2)
#endif
        for (int b = 0; b < B; ++b) {
            if (!mem) { status[b] = CT_ALLOC; failed = 1; continue; }
            select_instance(&c, b, mb, x0, qa, qb, qc, pairs, pw);
            select_obstacles(&c, b, ocen, ow);
            status[b] = solve_instance(&c, theta0 + b * N, lb + b * N, ub + b * N, opts[4], opts[5], max_iter,
                                  theta + b * N, cost + b, iterations + b);
        }
        free(mem);
        free(iw);
    }
    return failed;
}

/* The local problems (4.9) of B ADMM agents, straight from their slot arrays: agent b has
 * mb[b] = 1 + its neighbour count robots; x0 (B, M, d), y, z, theta0 (B, M, 2) slot-aligned.
 * local: [qa0, qb0 (of slot 0's theta deviation, 2 each), qc0, rho, pair weight, theta_max].
 * fixed (B, M): 1 where a slot's theta is held at 0 (a neighbour presumed dead: a fixed obstacle).
 * Builds F = deviation + sum_s w phi + y (theta - z) + rho/2 |theta - z|^2 per agent and solves. */
int ct_solve_local(int B, const int* ints, const double* opts, const double* local, const int* mb, const int* fixed,
                   const double* x0, const double* y, const double* z, const double* theta0, double* theta,
                   double* cost, int* status, int* iterations, const int* oints, const double* oreal, const int* onv, const double* overt, const double* ocen, const double* ow) {
    const int M = ints[0], max_iter = ints[7], threads = ints[8] > 0 ? ints[8] : 1;
    const size_t N = 2 * (size_t)M;
    const int P = M > 1 ? M - 1 : 1;
    const double rho = local[5], weight = local[6], bound = local[7];
    int failed = 0;
    int localints[9];
    memcpy(localints, ints, sizeof(localints));
    localints[6] = P;
#ifdef _OPENMP
#pragma omp parallel num_threads(threads) if (threads > 1 && B >= 2 * threads) reduction(| : failed)
#endif
    {
        Ctx c;
        casadi_int* iw;
        obstacles_setup(&c, oints, oreal, onv, overt);
        double* mem = setup(&c, localints, opts, &iw);
        double* buf = malloc(sizeof(double) * (4 * N + P));
        int* pairs = malloc(sizeof(int) * 2 * P);
        if (pairs) for (int s = 0; s < P; ++s) { pairs[2 * s] = 0; pairs[2 * s + 1] = s + 1; }
#ifdef _OPENMP
#pragma omp for schedule(dynamic, 2)
#endif
        for (int b = 0; b < B; ++b) {
            if (!mem || !buf || !pairs) { status[b] = CT_ALLOC; failed = 1; continue; }
            double *qa = buf, *qb = qa + N, *lb = qb + N, *ub = lb + N, *pw = ub + N;
            const double *yb = y + b * N, *zb = z + b * N;
            const int n = 2 * mb[b];
            double qc = local[4];
            for (int v = 0; v < n; ++v) {
                qa[v] = rho / 2 + (v < 2 ? local[v] : 0.0);
                qb[v] = yb[v] - rho * zb[v] + (v < 2 ? local[2 + v] : 0.0);
                qc += -yb[v] * zb[v] + rho / 2 * zb[v] * zb[v];
                const int held = fixed[(size_t)b * M + v / 2];
                lb[v] = held ? 0.0 : -bound;
                ub[v] = held ? 0.0 : bound;
            }
            for (int s = 0; s < P; ++s) pw[s] = s + 1 < mb[b] ? weight : 0.0;
            c.m = mb[b];
            c.x0 = x0 + (size_t)b * M * c.d;
            c.qa = qa; c.qb = qb; c.qc = qc; c.pairs = pairs; c.pw = pw;
            select_obstacles(&c, b, ocen, ow);
            status[b] = solve_instance(&c, theta0 + b * N, lb, ub, opts[4], opts[5], max_iter, theta + b * N, cost + b,
                                  iterations + b);
        }
        free(mem);
        free(iw);
        free(buf);
        free(pairs);
    }
    return failed;
}

/* The cost, its exact gradient (B, 2M) and Hessian (B, 2M, 2M; leading 2mb block) at theta. */
int ct_cost(int B, const int* ints, const double* opts, const int* mb, const double* x0, const double* qa,
            const double* qb, const double* qc, const int* pairs, const double* pw, const double* theta, double* cost,
            double* grad, double* hess, const int* oints, const double* oreal, const int* onv, const double* overt, const double* ocen, const double* ow) {
    const size_t N = 2 * (size_t)ints[0];
    Ctx c;
    casadi_int* iw;
    obstacles_setup(&c, oints, oreal, onv, overt);
    if (c.omode == 2) c.omode = 0; /* constraints are not part of the cost */
    double* mem = setup(&c, ints, opts, &iw);
    if (!mem) return 1;
    for (int b = 0; b < B; ++b) {
        select_instance(&c, b, mb, x0, qa, qb, qc, pairs, pw);
        select_obstacles(&c, b, ocen, ow);
        cost[b] = evaluate(&c, theta + b * N, grad + b * N, hess + b * N * N);
    }
    free(mem);
    free(iw);
    return 0;
}
