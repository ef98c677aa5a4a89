/* The contact check compiled (curvetrack sim/contacts.py, block_closest): over B blocks of S steps
 * of N robots in d = 2 or 3 dimensions, positions pos (B, S, N, d) (or (B, N, S, d) with
 * `by_robot`: as the cascade's engine records them), each block's closest centre
 * distance closest (B) and the pairs i < j closer than `contact` at some step, in the order of i
 * then j, with the flat index of the first such step.
 *
 * Exact, as the array version: every robot's reach (its farthest distance from its last position
 * over the steps, bounded by the box its positions span) and one pair's largest distance at the
 * blocks' ends bound which pairs can be some block's closest or touch; only those are measured at
 * every step. A distance is the square root of its squares summed as the array version sums them
 * (NumPy's einsum over three columns: the first, the third, then the second), so both give the
 * same bits. Returns the number of pairs in contact (at most `cap` are written), -1 if memory ran
 * out, -2 if a position is not finite (the caller's array version says what that means). */
#include "kernel.h"

/* The position of robot i at step s of block b. */
#define CT_AT(b, s, i) (by_robot ? pos + ((((size_t)(b) * N + (i)) * S + (s)) * d) : pos + ((((size_t)(b) * S + (s)) * N + (i)) * d))

static inline double ct_square(const double* a, const double* b, int d) {
    const double x = a[0] - b[0], y = a[1] - b[1];
    if (d == 2) return x * x + y * y;
    const double z = a[2] - b[2];
    return (x * x + z * z) + y * y;
}

/* The box each robot's positions span, low and high (N, d) (holding its last position on entry),
 * in one pass in the order of memory; *finite_out 0 if a position is not finite. */
static void ct_span(int B, int S, int N, int d, int by_robot, const double* restrict pos, double* restrict low,
                    double* restrict high, int* finite_out) {
    int finite = 1;
    if (!by_robot) {
        const size_t width = (size_t)N * d;
        for (size_t t = 0; t < (size_t)B * S; ++t) {
            const double* restrict row = pos + t * width;
            for (size_t m = 0; m < width; ++m) {
                const double v = row[m];
                finite &= v - v == 0.0;  /* false for inf and NaN */
                low[m] = v < low[m] ? v : low[m];
                high[m] = v > high[m] ? v : high[m];
            }
        }
    } else {  /* the cascade's layout, in three dimensions */
        for (int i = 0; i < N; ++i) {
            double x0 = low[i * 3], y0 = low[i * 3 + 1], z0 = low[i * 3 + 2];
            double x1 = high[i * 3], y1 = high[i * 3 + 1], z1 = high[i * 3 + 2];
            for (int b = 0; b < B; ++b) {
                const double* restrict row = pos + ((size_t)b * N + i) * S * 3;  /* this robot's S steps */
                for (int s = 0; s < S; ++s) {
                    const double x = row[3 * s], y = row[3 * s + 1], z = row[3 * s + 2];
                    finite &= (x - x == 0.0) & (y - y == 0.0) & (z - z == 0.0);
                    x0 = x < x0 ? x : x0, y0 = y < y0 ? y : y0, z0 = z < z0 ? z : z0;
                    x1 = x > x1 ? x : x1, y1 = y > y1 ? y : y1, z1 = z > z1 ? z : z1;
                }
            }
            low[i * 3] = x0, low[i * 3 + 1] = y0, low[i * 3 + 2] = z0;
            high[i * 3] = x1, high[i * 3 + 1] = y1, high[i * 3 + 2] = z1;
        }
    }
    *finite_out = finite;
}

static inline double ct_distance(const double* a, const double* b, int d) { return sqrt(ct_square(a, b, d)); }

long long ct_block_closest(int B, int S, int N, int d, int by_robot, const double* pos, double contact,
                           double margin, double* closest, long long* pairs, long long* first, long long cap) {
    double* buffer = malloc(sizeof(double) * (size_t)N * (1 + 3 * d) + sizeof(int) * (size_t)N + 1);
    if (!buffer) return -1;
    /* last (N, d): the positions at the last step; low, high (N, d): the box each robot's span */
    double *reach = buffer, *last = buffer + N, *low = last + (size_t)N * d, *high = low + (size_t)N * d;
    for (int i = 0; i < N; ++i) memcpy(last + (size_t)i * d, CT_AT(B - 1, S - 1, i), sizeof(double) * d);
    memcpy(low, last, sizeof(double) * (size_t)N * d);
    memcpy(high, last, sizeof(double) * (size_t)N * d);
    int finite = 1;
    ct_span(B, S, N, d, by_robot, pos, low, high, &finite);
    if (!finite) { free(buffer); return -2; }
    for (int i = 0; i < N; ++i) {
        double sum = 0.0;
        for (int k = 0; k < d; ++k) {
            const double far = fmax(high[i * d + k] - last[i * d + k], last[i * d + k] - low[i * d + k]);
            sum += far * far;
        }
        reach[i] = sqrt(sum);
    }
    int bi = 0, bj = 1;  /* a closest pair at the last step (squares compared: no roots) */
    double best = INFINITY;
    for (int i = 0; i < N; ++i)
        for (int j = i + 1; j < N; ++j) {
            const double square = ct_square(last + i * d, last + j * d, d);
            if (square < best) { best = square; bi = i; bj = j; }
        }
    double bound = 0.0;  /* every block's closest is at most this pair's distance at the block's end */
    for (int b = 0; b < B; ++b) {
        const double dist = ct_distance(CT_AT(b, S - 1, bi), CT_AT(b, S - 1, bj), d);
        bound = dist > bound ? dist : bound;
    }
    const double reach_limit = fmax(bound, contact) + margin;
    for (int b = 0; b < B; ++b) closest[b] = INFINITY;
    long long found = 0;
    int* near = (int*)(high + (size_t)N * d);  /* the j > i whose pair with i is measured */
    for (int i = 0; i < N; ++i) {
        /* |last_i - last_j| - reach_i - reach_j > reach_limit: neither some block's closest nor in
         * contact (compared squared, both sides positive; the margin covers their rounding) */
        int count = 0;
        for (int j = i + 1; j < N; ++j) {
            const double limit = reach_limit + reach[i] + reach[j];
            near[count] = j;
            count += ct_square(last + i * d, last + j * d, d) <= limit * limit;
        }
        for (int c = 0; c < count; ++c) {
            const int j = near[c];
            long long touched = -1;
            for (int b = 0; b < B; ++b)
                for (int s = 0; s < S; ++s) {
                    const double dist = ct_distance(CT_AT(b, s, i), CT_AT(b, s, j), d);
                    closest[b] = dist < closest[b] ? dist : closest[b];
                    if (touched < 0 && dist < contact) touched = (long long)b * S + s;
                }
            if (touched >= 0) {
                if (found < cap) { pairs[2 * found] = i; pairs[2 * found + 1] = j; first[found] = touched; }
                ++found;
            }
        }
    }
    free(buffer);
    return found;
}
