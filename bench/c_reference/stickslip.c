/* Fixed-step reference of the Coulomb stick-slip cycle: detachment and stop times.
 *
 * An independent check of the simulator's closed-form sticks
 * (shear_cell/plate/kernels.py, shear_cell/motor/drive.py reach_time):
 * here the stick is stepped on the fixed grid t_n = n dt like any other
 * phase, and a detachment is found inside the step where the spring first
 * exceeds the static threshold, by bisection on the stretch s(t) (no
 * closed-form solve). Slips are classical RK4 on the same grid (the first
 * step from the detachment to the next grid point), the stop located by
 * bisection on the step length.
 *
 *   s' = omega(t) - v,  phi' = v,  I v' = kappa s - tau0   (sliding)
 *   stuck while kappa s <= tau0 + dtau;  omega(t) = w0 + slope t
 *
 * Usage: stickslip T_END DT KAPPA INERTIA TAU0 DTAU W0 SLOPE
 * Prints one line per transition, "detach T PHI S" or "stop T PHI S"
 * (%.17g), then "steps N seconds W".
 */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

static double KAPPA, INERTIA, TAU0, DTAU, W0, SLOPE;

static double omega(double t) { return W0 + SLOPE * t; }

/* integral of omega over [a, b] (exact: omega is linear) */
static double drive(double a, double b) { return (b - a) * (W0 + 0.5 * SLOPE * (a + b)); }

/* one RK4 step of length h from (t, s, phi, v) */
static void rk4(double h, double t, double s, double phi, double v, double *s1, double *p1, double *v1) {
    double k1p = v > 0.0 ? v : 0.0, k1s = omega(t) - k1p, k1v = (KAPPA * s - TAU0) / INERTIA;
    double s2 = s + 0.5 * h * k1s, v2 = v + 0.5 * h * k1v;
    double k2p = v2 > 0.0 ? v2 : 0.0, k2s = omega(t + 0.5 * h) - k2p, k2v = (KAPPA * s2 - TAU0) / INERTIA;
    double s3 = s + 0.5 * h * k2s, v3 = v + 0.5 * h * k2v;
    double k3p = v3 > 0.0 ? v3 : 0.0, k3s = omega(t + 0.5 * h) - k3p, k3v = (KAPPA * s3 - TAU0) / INERTIA;
    double s4 = s + h * k3s, v4 = v + h * k3v;
    double k4p = v4 > 0.0 ? v4 : 0.0, k4s = omega(t + h) - k4p, k4v = (KAPPA * s4 - TAU0) / INERTIA;
    *s1 = s + h / 6.0 * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
    *p1 = phi + h / 6.0 * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
    *v1 = v + h / 6.0 * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
}

int main(int argc, char **argv) {
    if (argc != 9) {
        fprintf(stderr, "usage: stickslip T_END DT KAPPA INERTIA TAU0 DTAU W0 SLOPE\n");
        return 2;
    }
    double t_end = atof(argv[1]), dt = atof(argv[2]);
    KAPPA = atof(argv[3]); INERTIA = atof(argv[4]); TAU0 = atof(argv[5]); DTAU = atof(argv[6]);
    W0 = atof(argv[7]); SLOPE = atof(argv[8]);
    double thr = TAU0 + DTAU;
    double t = 0.0, s = 0.0, phi = 0.0, v = 0.0;
    double comp = 0.0;  /* Kahan compensation of s while stuck */
    int stuck = 1;
    long n = 0, steps = 0;
    struct timespec c0, c1;
    clock_gettime(CLOCK_MONOTONIC, &c0);
    while (t < t_end) {
        double t_next = (n + 1) * dt;
        if (t_next > t_end) t_next = t_end;
        if (stuck) {
            double y = drive(t, t_next) - comp;
            double s_next = s + y;
            ++steps;
            if (KAPPA * s_next > thr) {  /* detachment inside (t, t_next]: bisect on s(t) */
                double lo = t, hi = t_next;
                for (int i = 0; i < 200 && hi - lo > 0.0; ++i) {
                    double mid = 0.5 * (lo + hi);
                    if (mid <= lo || mid >= hi) break;
                    if (KAPPA * (s + (drive(t, mid) - comp)) > thr) hi = mid; else lo = mid;
                }
                s = s + (drive(t, hi) - comp);
                comp = 0.0;
                t = hi;
                v = 0.0;
                stuck = 0;
                printf("detach %.17g %.17g %.17g\n", t, phi, s);
                if (t >= t_next) ++n;
                continue;
            }
            comp = (s_next - s) - y;
            s = s_next;
            t = t_next;
            ++n;
            continue;
        }
        double s1, p1, v1, h = t_next - t;
        rk4(h, t, s, phi, v, &s1, &p1, &v1);
        ++steps;
        if (v1 < 0.0) {  /* stop inside the step: bisect on the step length */
            double lo = 0.0, hi = h;
            for (int i = 0; i < 200; ++i) {
                double mid = 0.5 * (lo + hi);
                if (mid <= lo || mid >= hi) break;
                double sm, pm, vm;
                rk4(mid, t, s, phi, v, &sm, &pm, &vm);
                if (vm >= 0.0) lo = mid; else hi = mid;
            }
            rk4(lo, t, s, phi, v, &s1, &p1, &v1);
            t = t + lo;
            s = s1;
            phi = p1;
            v = 0.0;
            stuck = 1;
            printf("stop %.17g %.17g %.17g\n", t, phi, s);
            if (t >= t_next) ++n;
            continue;
        }
        s = s1;
        phi = p1;
        v = v1;
        t = t_next;
        ++n;
    }
    clock_gettime(CLOCK_MONOTONIC, &c1);
    printf("steps %ld seconds %.9f\n", steps, (c1.tv_sec - c0.tv_sec) + 1e-9 * (c1.tv_nsec - c0.tv_nsec));
    return 0;
}
