/* The cascade's inner loops in C (curvetrack sim/cascade_compiled.py): for K controller periods,
 * the backstepping law (CasADi-generated `ctrl`), the non-finite fallback, the controller's
 * state update, the plant's steps (CasADi-generated `quad_period`), the collision checks at every
 * plant step and the samples the trace keeps. Exactly the per-period work of the Python loop in
 * sim/cascade.py, which the tests hold it to. */
#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#ifndef casadi_int
#define casadi_int long long int
#endif

int ctrl(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int ctrl_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);
int quad_period(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int quad_period_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

/* x (N, 18) and mem (N, 6: X_xi, X_psi, T, T') are updated in place. Per period k: ref (K, N, 18),
 * est (K, 6: b/m, b'/m or zeros), forces (K, 3 (2 steps + 1)). Records: state at the period's start
 * rec_x (K, N, 18), applied wrench at its first plant step rec_applied (K, N, 4), the smallest pair
 * distance over its plant steps rec_min (K). colliding (N, N) bytes, saturated (N) step counts,
 * counters[0] += control fallbacks. Returns the periods done; counters[1] = 1 if the state became
 * non-finite in the last of them. opts: dt_control, thrust limits (2), contact distance, threads
 * (vehicles are shared among OpenMP threads when there are at least two per thread). */
int cascade_chunk(int N, int K, int steps, const double* opts, double* x, double* mem, const double* ref,
                  const double* est, const double* forces, double* rec_x, double* rec_applied, double* rec_min,
                  unsigned char* colliding, long long* saturated, long long* counters) {
    const double dt = opts[0], lo = opts[1], hi = opts[2], contact = opts[3];
    const int threads = opts[4] >= 1 ? (int)opts[4] : 1;
    casadi_int a1, r1, i1, w1, a2, r2, i2, w2;
    ctrl_work(&a1, &r1, &i1, &w1);
    quad_period_work(&a2, &r2, &i2, &w2);
    const casadi_int siw = (i1 > i2 ? i1 : i2) + 1, sw = (w1 > w2 ? w1 : w2) + 1;
    double* w = malloc(sizeof(double) * sw * threads);
    casadi_int* iw = malloc(sizeof(casadi_int) * siw * threads);
    double* pos = malloc(sizeof(double) * (size_t)N * steps * 3);
    if (!w || !iw || !pos) { free(w); free(iw); free(pos); return -1; }
    counters[1] = 0;
    int k;
    for (k = 0; k < K; ++k) {
        const double* rk = ref + (size_t)k * N * 18;
        const double* fk = forces + (size_t)k * 3 * (2 * steps + 1);
        memcpy(rec_x + (size_t)k * N * 18, x, sizeof(double) * N * 18);
        int lost = 0;
        long long fallbacks = 0;
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) if (threads > 1 && N >= 2 * threads) reduction(| : lost) reduction(+ : fallbacks) schedule(static)
#endif
        for (int i = 0; i < N; ++i) {
#ifdef _OPENMP
            const int tid = omp_get_thread_num();
#else
            const int tid = 0;
#endif
            double* wt = w + (size_t)tid * sw;
            casadi_int* iwt = iw + (size_t)tid * siw;
            double* xi = x + 18 * i;
            double* mi = mem + 6 * i;
            double out[18]; /* thrust'', torque (3), z1 (3), z4, ... */
            const double* carg[4] = {xi, rk + 18 * i, mi, est + 6 * k};
            double* cres[1] = {out};
            ctrl(carg, cres, iwt, wt, 0);
            double u[6] = {mi[4], mi[5], out[0], out[1], out[2], out[3]};
            int finite = isfinite(out[0]) && isfinite(out[1]) && isfinite(out[2]) && isfinite(out[3]);
            double z1[3] = {out[4], out[5], out[6]}, z4 = out[7], ta = out[0];
            if (!finite) { /* zero torque, held thrust: never a non-finite command to a vehicle */
                fallbacks += 1;
                u[1] = 0.0; u[2] = 0.0; u[3] = u[4] = u[5] = 0.0;
                z1[0] = z1[1] = z1[2] = 0.0; z4 = 0.0; ta = 0.0;
            }
            /* The controller's state over the period (IntegralBackstepping.advance). */
            const double T = mi[4] + mi[5] * dt + 0.5 * ta * dt * dt;
            double Tr = mi[5] + ta * dt;
            const double Tc = T < lo ? lo : (T > hi ? hi : T);
            if (Tc != T) Tr = 0.0;
            for (int c = 0; c < 3; ++c) mi[c] += z1[c] * dt;
            mi[3] += z4 * dt;
            mi[4] = Tc;
            mi[5] = Tr;
            /* The plant over the period. */
            double xf[18], sat[64], applied[4];
            double* ppos = pos + (size_t)i * steps * 3;
            const double* parg[3] = {xi, u, fk};
            double* pres[4] = {xf, ppos, sat, applied};
            quad_period(parg, pres, iwt, wt, 0);
            for (int j = 0; j < steps; ++j) saturated[i] += sat[j] > 0.5;
            memcpy(rec_applied + ((size_t)k * N + i) * 4, applied, sizeof(applied));
            memcpy(xi, xf, sizeof(xf));
            for (int c = 0; c < 15; ++c) lost = lost | (c >= 3 && c < 6 ? 0 : !isfinite(xi[c])); /* position, R */
        }
        counters[0] += fallbacks;
        double closest = INFINITY;
        for (int j = 0; j < steps; ++j)
            for (int a = 0; a < N; ++a)
                for (int b = a + 1; b < N; ++b) {
                    const double* pa = pos + ((size_t)a * steps + j) * 3;
                    const double* pb = pos + ((size_t)b * steps + j) * 3;
                    const double dx = pa[0] - pb[0], dy = pa[1] - pb[1], dz = pa[2] - pb[2];
                    const double dist = sqrt(dx * dx + dy * dy + dz * dz);
                    if (dist < closest) closest = dist;
                    if (dist < contact) colliding[(size_t)a * N + b] = 1;
                }
        rec_min[k] = closest;
        if (lost) { counters[1] = 1; ++k; break; }
    }
    free(w);
    free(iw);
    free(pos);
    return k;
}
