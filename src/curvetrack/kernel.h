/* What every compiled kernel of curvetrack shares (the fast solver's driver, the safety filter's,
 * the cascade's engine): the C library headers and CasADi's generated-function ABI, as
 * casadi.CodeGenerator writes it (with casadi_int = long long int, curvetrack.codegen). */
#ifndef CURVETRACK_KERNEL_H
#define CURVETRACK_KERNEL_H

#include <math.h>
#include <stdlib.h>
#include <string.h>
#ifdef _OPENMP
#include <omp.h>
#endif

#ifndef casadi_int
#define casadi_int long long int
#endif

/* A generated function NAME and its work-size query. */
#define CT_GENERATED(name)                                                                    \
    int name(const double** arg, double** res, casadi_int* iw, double* w, int mem);           \
    int name##_work(casadi_int* sz_arg, casadi_int* sz_res, casadi_int* sz_iw, casadi_int* sz_w);

#endif
