/* Reference C loop of the fixed-step scheme the numba kernel runs:
 * classical RK4 on (s, phi, v) with the log friction law, constant drive,
 * no landscape (D = 0), sliding (v > 0 throughout). Built by
 * bench/bench_kernels.py with gcc -O2 and called through ctypes. */
#include <math.h>

static double tau_d(double v, double tau0, double gamma, double omega0) {
    return tau0 + gamma * (v - 2.0 * omega0 * log1p(v / omega0));
}

void rk4_loop(long n, double h, double inertia, double kappa, double omega,
              double tau0, double gamma, double omega0, double *state) {
    double s = state[0], phi = state[1], v = state[2];
    const double inv_i = 1.0 / inertia;
    for (long i = 0; i < n; ++i) {
        double k1s = omega - v, k1p = v;
        double k1v = (kappa * s - tau_d(v, tau0, gamma, omega0)) * inv_i;
        double s2 = s + 0.5 * h * k1s, v2 = v + 0.5 * h * k1v;
        double k2s = omega - v2, k2p = v2;
        double k2v = (kappa * s2 - tau_d(v2, tau0, gamma, omega0)) * inv_i;
        double s3 = s + 0.5 * h * k2s, v3 = v + 0.5 * h * k2v;
        double k3s = omega - v3, k3p = v3;
        double k3v = (kappa * s3 - tau_d(v3, tau0, gamma, omega0)) * inv_i;
        double s4 = s + h * k3s, v4 = v + h * k3v;
        double k4s = omega - v4, k4p = v4;
        double k4v = (kappa * s4 - tau_d(v4, tau0, gamma, omega0)) * inv_i;
        s += h / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
        phi += h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
        v += h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
    }
    state[0] = s; state[1] = phi; state[2] = v;
}
