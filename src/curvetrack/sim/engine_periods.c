/* The compiled engine's driver (curvetrack sim/engines.py): run a CasADi-generated function of one
 * vehicle and one controller period, `vehicle_period`, for K periods and N vehicles.
 *
 *   vehicle_period(x (nx), mem (nm), ref (nr), est (ne), b (nb))
 *     -> x_next (nx), mem_next (nm), positions (3 steps), saturated (1), applied (na), fallback (1), finite (1)
 *
 * Nothing physical is written here: the law, the fallback, the controller's update and the plant
 * are all inside vehicle_period (controllers/backstepping.py, dynamics/quadrotor.py). This only
 * moves the arrays: x (N, nx) and mem (N, nm) advance in place; per period k the references
 * ref (K, N, nr), est (K, ne) and b (K, nb) are shared by the vehicles where they are per period.
 * Records: the state at each period's start rec_x (K, N, nx), the applied wrench rec_applied
 * (K, N, na), the positions after each plant step rec_pos (K, N, steps, 3); saturated (N) step
 * counts, counters[0] += fallbacks; finite_out (N): 0 for a vehicle whose state became non-finite.
 * Returns the periods done: it stops after the period in which a state became non-finite, or -1
 * if memory ran out. Vehicles are shared among OpenMP threads when there are at least two per
 * thread, each running all of its K periods. */
#include "kernel.h"
CT_GENERATED(vehicle_period)

int ct_run_periods(int N, int K, const int* sizes, double* x, double* mem, const double* ref, const double* est,
                   const double* b, double* rec_x, double* rec_applied, double* rec_pos, long long* saturated,
                   long long* counters, double* finite_out) {
    const int nx = sizes[0], nm = sizes[1], nr = sizes[2], ne = sizes[3], nb = sizes[4], na = sizes[5];
    const int steps = sizes[6], threads = sizes[7] >= 1 ? sizes[7] : 1;
    casadi_int sa, sr, siw, sw;
    vehicle_period_work(&sa, &sr, &siw, &sw);
    siw += 1;
    sw += 1;
    double* w = malloc(sizeof(double) * sw * threads);
    casadi_int* iw = malloc(sizeof(casadi_int) * siw * threads);
    double* scratch = malloc(sizeof(double) * (size_t)(nx + nm + 3 + na) * N);
    /* per vehicle and period: plant steps at a rotor limit, whether the control fell back; per
     * vehicle: the period in which its state became non-finite (K: none) */
    long long* at_limit = malloc(sizeof(long long) * (size_t)K * N + 1);
    char* fell_back = malloc((size_t)K * N + 1);
    int* lost_at = malloc(sizeof(int) * (size_t)N + 1);
    if (!w || !iw || !scratch || !at_limit || !fell_back || !lost_at) {
        free(w); free(iw); free(scratch); free(at_limit); free(fell_back); free(lost_at);
        return -1;
    }
    /* Each vehicle runs its K periods on its own (its references are given for all of them): one
     * parallel region per call, not one per period; the periods after a vehicle's state became
     * non-finite anywhere are dropped below, as if every vehicle had stopped there. */
#ifdef _OPENMP
#pragma omp parallel for num_threads(threads) if (threads > 1 && N >= 2 * threads) schedule(static)
#endif
    for (int i = 0; i < N; ++i) {
#ifdef _OPENMP
        const int tid = omp_get_thread_num();
#else
        const int tid = 0;
#endif
        double* own = scratch + (size_t)i * (nx + nm + 3 + na);
        double *x_next = own, *mem_next = own + nx, *flags = own + nx + nm, *applied = own + nx + nm + 3;
        lost_at[i] = K;
        for (int k = 0; k < K; ++k) {
            const size_t at = (size_t)k * N + i;
            memcpy(rec_x + at * nx, x + (size_t)i * nx, sizeof(double) * nx);
            const double* arg[5] = {x + (size_t)i * nx, mem + (size_t)i * nm, ref + at * nr, est + (size_t)k * ne,
                                    b + (size_t)k * nb};
            double* res[7] = {x_next, mem_next, rec_pos + at * steps * 3, flags, applied, flags + 1, flags + 2};
            vehicle_period(arg, res, iw + (size_t)tid * siw, w + (size_t)tid * sw, 0);
            memcpy(x + (size_t)i * nx, x_next, sizeof(double) * nx);
            memcpy(mem + (size_t)i * nm, mem_next, sizeof(double) * nm);
            memcpy(rec_applied + at * na, applied, sizeof(double) * na);
            at_limit[at] = (long long)(flags[0] + 0.5);
            fell_back[at] = flags[1] > 0.5;
            if (flags[2] < 0.5) { lost_at[i] = k; break; }
        }
    }
    int done = K;
    for (int i = 0; i < N; ++i)
        if (lost_at[i] + 1 < done) done = lost_at[i] + 1;
    for (int i = 0; i < N; ++i) finite_out[i] = lost_at[i] == done - 1 ? 0.0 : 1.0;
    for (int k = 0; k < done; ++k)
        for (int i = 0; i < N; ++i) {
            saturated[i] += at_limit[(size_t)k * N + i];
            counters[0] += fell_back[(size_t)k * N + i];
        }
    free(w);
    free(iw);
    free(scratch);
    free(at_limit);
    free(fell_back);
    free(lost_at);
    return done;
}
