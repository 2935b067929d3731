/* Fixed-step RK4 of the hardening-spring closed loop (Fig. 1), the C baseline of the benchmarks.
 *
 * State y = [r, rdot, K1, K2, phi]; on each segment
 *   x1 = r - rdes, x2 = rdot, u = phi + K1 x1 + K2 x2, s = m0 x1 + m1 x2,
 *   r'' = (b u - c rdot - k1 r - k3 r^3) / mass, K1' = -s (g00 x1 + g01 x2),
 *   K2' = -s (g10 x1 + g11 x2), phi' = -lam s.
 * rk4_scalar integrates one run; rk4_block16 integrates runs 16 to a block, laid out as
 * structure of arrays, so the compiler vectorises the lane loop. Parameters come from Python.
 */
#include <math.h>

#define NS 5
#define LANES 16

typedef struct {
    double t0, t1, mass, b, c, k1, k3, rdes, m0, m1, g00, g01, g10, g11, lam;
} segment;

static inline void rhs(const segment *p, double lam, const double *y, double *dy)
{
    double x1 = y[0] - p->rdes, x2 = y[1];
    double u = y[4] + y[2] * x1 + y[3] * x2;
    double s = p->m0 * x1 + p->m1 * x2;
    dy[0] = y[1];
    dy[1] = (p->b * u - p->c * y[1] - p->k1 * y[0] - p->k3 * y[0] * y[0] * y[0]) / p->mass;
    dy[2] = -s * (p->g00 * x1 + p->g01 * x2);
    dy[3] = -s * (p->g10 * x1 + p->g11 * x2);
    dy[4] = -lam * s;
}

/* One run; returns the number of steps. y holds y0 on entry and y(t_end) on exit. */
long rk4_scalar(const segment *segs, int nseg, double dt, double lam, double *y)
{
    long steps = 0;
    double k1[NS], k2[NS], k3[NS], k4[NS], yt[NS];
    for (int s = 0; s < nseg; s++) {
        const segment *p = &segs[s];
        long n = lround((p->t1 - p->t0) / dt);
        double h = (p->t1 - p->t0) / n;
        for (long i = 0; i < n; i++) {
            rhs(p, lam, y, k1);
            for (int j = 0; j < NS; j++) yt[j] = y[j] + 0.5 * h * k1[j];
            rhs(p, lam, yt, k2);
            for (int j = 0; j < NS; j++) yt[j] = y[j] + 0.5 * h * k2[j];
            rhs(p, lam, yt, k3);
            for (int j = 0; j < NS; j++) yt[j] = y[j] + h * k3[j];
            rhs(p, lam, yt, k4);
            for (int j = 0; j < NS; j++) y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j]);
        }
        steps += n;
    }
    return steps;
}

static inline void rhs16(const segment *p, const double *lam, const double y[NS][LANES],
                         double dy[NS][LANES])
{
    for (int l = 0; l < LANES; l++) {
        double x1 = y[0][l] - p->rdes, x2 = y[1][l];
        double u = y[4][l] + y[2][l] * x1 + y[3][l] * x2;
        double s = p->m0 * x1 + p->m1 * x2;
        dy[0][l] = y[1][l];
        dy[1][l] = (p->b * u - p->c * y[1][l] - p->k1 * y[0][l]
                    - p->k3 * y[0][l] * y[0][l] * y[0][l]) / p->mass;
        dy[2][l] = -s * (p->g00 * x1 + p->g01 * x2);
        dy[3][l] = -s * (p->g10 * x1 + p->g11 * x2);
        dy[4][l] = -lam[l] * s;
    }
}

/* n_runs runs (a multiple of 16), run i with lam[i]; y is (n_runs, NS), y0 in, y(t_end) out. */
void rk4_block16(const segment *segs, int nseg, double dt, const double *lam, double *y, long n_runs)
{
    double yb[NS][LANES], yt[NS][LANES], k1[NS][LANES], k2[NS][LANES], k3[NS][LANES], k4[NS][LANES];
    for (long blk = 0; blk < n_runs; blk += LANES) {
        for (int j = 0; j < NS; j++)
            for (int l = 0; l < LANES; l++) yb[j][l] = y[(blk + l) * NS + j];
        const double *lb = lam + blk;
        for (int s = 0; s < nseg; s++) {
            const segment *p = &segs[s];
            long n = lround((p->t1 - p->t0) / dt);
            double h = (p->t1 - p->t0) / n;
            for (long i = 0; i < n; i++) {
                rhs16(p, lb, yb, k1);
                for (int j = 0; j < NS; j++) for (int l = 0; l < LANES; l++) yt[j][l] = yb[j][l] + 0.5 * h * k1[j][l];
                rhs16(p, lb, yt, k2);
                for (int j = 0; j < NS; j++) for (int l = 0; l < LANES; l++) yt[j][l] = yb[j][l] + 0.5 * h * k2[j][l];
                rhs16(p, lb, yt, k3);
                for (int j = 0; j < NS; j++) for (int l = 0; l < LANES; l++) yt[j][l] = yb[j][l] + h * k3[j][l];
                rhs16(p, lb, yt, k4);
                for (int j = 0; j < NS; j++) for (int l = 0; l < LANES; l++)
                    yb[j][l] += h / 6.0 * (k1[j][l] + 2.0 * k2[j][l] + 2.0 * k3[j][l] + k4[j][l]);
            }
        }
        for (int j = 0; j < NS; j++)
            for (int l = 0; l < LANES; l++) y[(blk + l) * NS + j] = yb[j][l];
    }
}
