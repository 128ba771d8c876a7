/* Fixed-step RK4 of the shear-cell slip (log law, no landscape), the same
 * scheme and equations as shear_cell/plate/kernels.py slip_step (rk4):
 *   s' = omega - v, phi' = v, I v' = kappa s - tau_d(v).
 * Usage: rk4 NSTEPS DT  -> prints "phi v seconds" */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static const double KAPPA = 0.36, INERTIA = 0.01, TAU0 = 0.1, GAM = 0.03, W0 = 0.1, OMEGA = 1.0;

static double tau_d(double v) {
    if (v >= 0.0) return TAU0 + GAM * (v - 2.0 * W0 * log1p(v / W0));
    return TAU0 - GAM * v;
}

int main(int argc, char **argv) {
    long n = argc > 1 ? atol(argv[1]) : 1000000;
    double h = argc > 2 ? atof(argv[2]) : 1e-4;
    double s = TAU0 / KAPPA, phi = 0.0, v = 0.0, inv_i = 1.0 / INERTIA;
    struct timespec a, b;
    clock_gettime(CLOCK_MONOTONIC, &a);
    for (long i = 0; i < n; ++i) {
        double k1p = v > 0.0 ? v : 0.0, k1s = OMEGA - k1p, k1v = (KAPPA * s - tau_d(v)) * inv_i;
        double s2 = s + 0.5 * h * k1s, v2 = v + 0.5 * h * k1v;
        double k2p = v2 > 0.0 ? v2 : 0.0, k2s = OMEGA - k2p, k2v = (KAPPA * s2 - tau_d(v2)) * inv_i;
        double s3 = s + 0.5 * h * k2s, v3 = v + 0.5 * h * k2v;
        double k3p = v3 > 0.0 ? v3 : 0.0, k3s = OMEGA - k3p, k3v = (KAPPA * s3 - tau_d(v3)) * inv_i;
        double s4 = s + h * k3s, v4 = v + h * k3v;
        double k4p = v4 > 0.0 ? v4 : 0.0, k4s = OMEGA - k4p, k4v = (KAPPA * s4 - tau_d(v4)) * inv_i;
        double c = h / 6.0;
        s += c * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
        phi += c * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
        v += c * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    }
    clock_gettime(CLOCK_MONOTONIC, &b);
    printf("%.17g %.17g %.9f\n", phi, v, (b.tv_sec - a.tv_sec) + 1e-9 * (b.tv_nsec - a.tv_nsec));
    return 0;
}
