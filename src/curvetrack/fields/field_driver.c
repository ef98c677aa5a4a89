/* The 3-D field's driver (curvetrack fields/compiled.py): the modulated, saturated field (3.5),
 * (3.11), (3.15) of N robots at one time, from four CasADi-generated functions of one robot or
 * one pair, written once in fields/spatial.py and fields/modulation.py:
 *
 *   surfaces(p (3), t (1)) -> s (10): alpha (2), grad alpha1, grad alpha2 (3 + 3), d alpha / dt (2)
 *   field_terms(s (10)) -> terms (12): -f(grad alpha1^2), -f(grad alpha2^2), grad a1 x grad a2, p
 *   field_pair(p_i, p_j, alpha_i, alpha_j, tangent_i, tangent_j, j_first, settings (3)) -> factors (4)
 *   field_finish(terms (12), xi (4), v_max (1)) -> raw (3), velocity (3), modulation (4)
 *
 * Nothing physical is written here. This only moves the arrays and forms each robot's products
 * xi (4) over its pairs in their order (as np.multiply.at does), from the directed pairs (P) the
 * caller found. Outputs: surf (N, 10), raw (N, 3), velocity (N, 3), modulation (N, 4). Returns 0,
 * or -1 if memory ran out. */
#include "kernel.h"
CT_GENERATED(surfaces)
CT_GENERATED(field_terms)
CT_GENERATED(field_pair)
CT_GENERATED(field_finish)

typedef int (*ct_work_query)(casadi_int*, casadi_int*, casadi_int*, casadi_int*);

int ct_field(int N, int P, double t, const double* settings, const double* positions, const long long* pair_i,
             const long long* pair_j, double* surf, double* raw, double* velocity, double* modulation) {
    ct_work_query queries[4] = {surfaces_work, field_terms_work, field_pair_work, field_finish_work};
    casadi_int siw = 0, sw = 0;
    for (int q = 0; q < 4; ++q) {
        casadi_int a, r, iw_size, w_size;
        queries[q](&a, &r, &iw_size, &w_size);
        if (iw_size > siw) siw = iw_size;
        if (w_size > sw) sw = w_size;
    }
    double* w = malloc(sizeof(double) * (size_t)(sw + 1));
    casadi_int* iw = malloc(sizeof(casadi_int) * (size_t)(siw + 1));
    double* terms = malloc(sizeof(double) * (size_t)N * 12 + 1);
    double* xi = malloc(sizeof(double) * (size_t)N * 4 + 1);
    if (!w || !iw || !terms || !xi) { free(w); free(iw); free(terms); free(xi); return -1; }
    for (int i = 0; i < N; ++i) {
        const double* arg[2] = {positions + (size_t)i * 3, &t};
        double* res[1] = {surf + (size_t)i * 10};
        surfaces(arg, res, iw, w, 0);
        const double* targ[1] = {surf + (size_t)i * 10};
        double* tres[1] = {terms + (size_t)i * 12};
        field_terms(targ, tres, iw, w, 0);
        for (int c = 0; c < 4; ++c) xi[(size_t)i * 4 + c] = 1.0;
    }
    for (int k = 0; k < P; ++k) {
        const long long i = pair_i[k], j = pair_j[k];
        const double j_first = j < i ? 1.0 : 0.0;
        double factors[4];
        const double* arg[8] = {positions + i * 3, positions + j * 3, surf + i * 10, surf + j * 10,
                                terms + i * 12 + 6, terms + j * 12 + 6, &j_first, settings};
        double* res[1] = {factors};
        field_pair(arg, res, iw, w, 0);
        for (int c = 0; c < 4; ++c) xi[i * 4 + c] *= factors[c];
    }
    for (int i = 0; i < N; ++i) {
        const double* arg[3] = {terms + (size_t)i * 12, xi + (size_t)i * 4, settings + 3};
        double* res[3] = {raw + (size_t)i * 3, velocity + (size_t)i * 3, modulation + (size_t)i * 4};
        field_finish(arg, res, iw, w, 0);
    }
    free(w);
    free(iw);
    free(terms);
    free(xi);
    return 0;
}
