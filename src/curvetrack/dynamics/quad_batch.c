/* Run the CasADi-generated quad_period (one vehicle, one controller period) for N vehicles.
 * x (N, 18), u (N, 6), b (3 (2 steps + 1)) shared; outputs x_final (N, 18), positions (N, 3 steps),
 * saturated (N, steps), applied wrench (N, 4). Returns 0, or 1 if memory ran out. */
#include <stdlib.h>

#ifndef casadi_int
#define casadi_int long long int
#endif

int quad_period(const double** arg, double** res, casadi_int* iw, double* w, int mem);
int quad_period_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

int quad_batch(int N, int steps, const double* x, const double* u, const double* b, double* x_final,
               double* positions, double* saturated, double* applied) {
    casadi_int sa, sr, siw, sw;
    quad_period_work(&sa, &sr, &siw, &sw);
    double* w = malloc(sizeof(double) * (sw > 0 ? sw : 1));
    casadi_int* iw = malloc(sizeof(casadi_int) * (siw > 0 ? siw : 1));
    if (!w || !iw) { free(w); free(iw); return 1; }
    for (int i = 0; i < N; ++i) {
        const double* arg[3] = {x + 18 * i, u + 6 * i, b};
        double* res[4] = {x_final + 18 * i, positions + 3 * steps * i, saturated + steps * i, applied + 4 * i};
        quad_period(arg, res, iw, w, 0);
    }
    free(w);
    free(iw);
    return 0;
}
