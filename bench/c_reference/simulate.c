/* The compute + I/O limit of `shear-cell simulate`: the same scene, the same fixed step, the
 * same samples written, in plain C (gcc -O2), as raw binary.
 *
 * Model (physics.md): I phi'' = kappa s - tau_d(phi') - tau_s(phi), s' = omega_D - phi', phi' >= 0,
 * log friction tau_d(v) = tau0 + gamma (v - 2 omega0 ln(1 + v/omega0)); stick while
 * kappa s <= tau0 + tau_s (detach as soon as it is exceeded); fixed-step RK4 of step dt
 * through slips and sticks (a stop inside a step is clamped to v = 0 at its end).
 * Landscape in the plate angle, updated exactly over each step's angle increment h:
 *   ou:    tau_s <- tau_s e^{-a h} + sqrt(D/a (1 - e^{-2 a h})) N(0,1)
 *   gamma: |X|^2 of an n = 2 shape dimensional OU vector of rate a/2 (one normal along X and a
 *          chi-square(n - 1) for the rest: exact in law, the same cost for every shape),
 *          tau_s = sqrt(D/a) (|X|^2 - n) / sqrt(2 n).
 * Output, as `shear-cell simulate` records it: every output sample k/output_rate whose index is a
 * multiple of GT_EVERY goes to GT_FILE (12 doubles: t, theta_D, s, phi, omega_D, omega_D - v, v,
 * kappa s, kappa s, tau, tau_d, tau_s: the ground-truth joint states and friction), and every
 * encoder sample k/encoder_rate to ENC_FILE (3 doubles: t, floor-quantized theta_D and phi);
 * "-" writes nothing. The encoder and output rates must divide 1/dt (samples fall on steps).
 *
 * Usage: simulate DURATION DT KAPPA INERTIA OMEGA TAU0 GAMMA OMEGA0 LAW(none|ou|gamma) D A SHAPE
 *                 OUTPUT_RATE GT_EVERY ENCODER_RATE RESOLUTION SEED GT_FILE ENC_FILE
 * Prints: "phi_end stuck_fraction gt_samples enc_samples bytes seconds" (seconds: CPU work + writes).
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

static uint64_t rng[4];

static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }

static uint64_t next_u64(void) { /* xoshiro256** */
    uint64_t r = rotl(rng[1] * 5, 7) * 9, t = rng[1] << 17;
    rng[2] ^= rng[0]; rng[3] ^= rng[1]; rng[1] ^= rng[2]; rng[0] ^= rng[3]; rng[2] ^= t; rng[3] = rotl(rng[3], 45);
    return r;
}

static double uniform(void) { return (next_u64() >> 11) * 0x1.0p-53; }

static double normal(void) { /* Marsaglia polar, one of each pair kept */
    static int have = 0;
    static double spare;
    if (have) { have = 0; return spare; }
    double u, v, q;
    do { u = 2.0 * uniform() - 1.0; v = 2.0 * uniform() - 1.0; q = u * u + v * v; } while (q >= 1.0 || q == 0.0);
    double f = sqrt(-2.0 * log(q) / q);
    spare = v * f; have = 1;
    return u * f;
}

static double gamma_variate(double k) { /* Marsaglia-Tsang, k >= 1 */
    double d = k - 1.0 / 3.0, c = 1.0 / sqrt(9.0 * d);
    for (;;) {
        double x = normal(), v = 1.0 + c * x;
        if (v <= 0.0) continue;
        v = v * v * v;
        double u = uniform();
        if (log(u) < 0.5 * x * x + d - d * v + d * log(v)) return d * v;
    }
}

static double KAPPA, INERTIA, OMEGA, TAU0, GAM, W0;

static double tau_d(double v) { return v > 0.0 ? TAU0 + GAM * (v - 2.0 * W0 * log1p(v / W0)) : TAU0; }

static double accel(double s, double v, double ts) { return (KAPPA * s - tau_d(v) - ts) / INERTIA; }

typedef struct { FILE *f; double *buf; size_t n, cap; size_t bytes; } Out;

static void put(Out *o, const double *rec, int k) {
    if (!o->f) return;
    if (o->n + k > o->cap) { fwrite(o->buf, sizeof(double), o->n, o->f); o->bytes += o->n * sizeof(double); o->n = 0; }
    memcpy(o->buf + o->n, rec, k * sizeof(double));
    o->n += k;
}

static void finish(Out *o) {
    if (!o->f) return;
    fwrite(o->buf, sizeof(double), o->n, o->f); o->bytes += o->n * sizeof(double); o->n = 0;
    fclose(o->f);
}

static Out open_out(const char *path) {
    Out o = {NULL, NULL, 0, 1 << 16, 0};
    if (strcmp(path, "-") != 0) {
        o.f = fopen(path, "wb");
        if (!o.f) { perror(path); exit(2); }
        o.buf = malloc(o.cap * sizeof(double));
    }
    return o;
}

int main(int argc, char **argv) {
    if (argc != 20) { fprintf(stderr, "usage: see the comment at the top of simulate.c\n"); return 2; }
    double duration = atof(argv[1]), dt = atof(argv[2]);
    KAPPA = atof(argv[3]); INERTIA = atof(argv[4]); OMEGA = atof(argv[5]);
    TAU0 = atof(argv[6]); GAM = atof(argv[7]); W0 = atof(argv[8]);
    const char *law = argv[9];
    double D = atof(argv[10]), a = atof(argv[11]), shape = atof(argv[12]);
    double out_rate = atof(argv[13]);
    long gt_every = atol(argv[14]);
    double enc_rate = atof(argv[15]), res = atof(argv[16]);
    uint64_t seed = strtoull(argv[17], NULL, 10);
    long out_steps = lround(1.0 / (out_rate * dt)), enc_steps = lround(1.0 / (enc_rate * dt));
    if (out_steps < 1 || enc_steps < 1 || fabs(out_steps * out_rate * dt - 1.0) > 1e-9
        || fabs(enc_steps * enc_rate * dt - 1.0) > 1e-9) {
        fprintf(stderr, "output and encoder rates must divide 1/dt\n");
        return 2;
    }
    for (int i = 0; i < 4; ++i) { seed += 0x9E3779B97F4A7C15ull; uint64_t z = seed;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull; z = (z ^ (z >> 27)) * 0x94D049BB133111EBull; rng[i] = z ^ (z >> 31); }
    int kind = strcmp(law, "ou") == 0 ? 1 : strcmp(law, "gamma") == 0 ? 2 : 0;
    double n = 2.0 * shape, sd = sqrt(D / a), y = n;  /* gamma: y = |X|^2, stationary start at its mean */
    double ts = 0.0;
    if (kind == 1) ts = sd * normal();
    if (kind == 2) { y = 2.0 * gamma_variate(0.5 * n); ts = sd * (y - n) / sqrt(2.0 * n); }
    Out gt = open_out(argv[18]), enc = open_out(argv[19]);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    long steps = lround(duration / dt);
    double s = (TAU0 + ts) / KAPPA, phi = 0.0, v = 0.0, theta = 0.0;
    int stuck = 1;
    long n_stuck = 0, n_gt = 0, n_enc = 0, k_out = 0;
    for (long i = 0; i <= steps; ++i) {
        if (i % out_steps == 0) {
            if (stuck) ++n_stuck;
            if (k_out % gt_every == 0) {
                double t = i * dt, spring = KAPPA * s, td = stuck ? spring - ts : tau_d(v);
                double rec[12] = {t, theta, s, phi, OMEGA, OMEGA - v, v, spring, spring, td + ts, td, ts};
                put(&gt, rec, 12); ++n_gt;
            }
            ++k_out;
        }
        if (i % enc_steps == 0) {
            double rec[3] = {i * dt, res > 0 ? floor(theta / res) * res : theta, res > 0 ? floor(phi / res) * res : phi};
            put(&enc, rec, 3); ++n_enc;
        }
        if (i == steps) break;
        theta += OMEGA * dt;
        if (stuck) {
            s += OMEGA * dt;
            if (KAPPA * s > TAU0 + ts) stuck = 0;
            continue;
        }
        double h = dt;
        double k1p = v, k1s = OMEGA - k1p, k1v = accel(s, v, ts);
        double v2 = fmax(v + 0.5 * h * k1v, 0.0), s2 = s + 0.5 * h * k1s;
        double k2p = v2, k2s = OMEGA - k2p, k2v = accel(s2, v2, ts);
        double v3 = fmax(v + 0.5 * h * k2v, 0.0), s3 = s + 0.5 * h * k2s;
        double k3p = v3, k3s = OMEGA - k3p, k3v = accel(s3, v3, ts);
        double v4 = fmax(v + h * k3v, 0.0), s4 = s + h * k3s;
        double k4p = v4, k4s = OMEGA - k4p, k4v = accel(s4, v4, ts);
        double c = h / 6.0;
        double dphi = c * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
        s += c * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
        phi += dphi;
        v += c * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
        if (dphi > 0.0 && kind == 1) {
            double e = exp(-a * dphi);
            ts = ts * e + sd * sqrt(1.0 - e * e) * normal();
        } else if (dphi > 0.0 && kind == 2) {
            double rho = exp(-0.5 * a * dphi), q = sqrt(1.0 - rho * rho), x = sqrt(y);
            double along = rho * x + q * normal();  /* the component along X; the others start at 0 */
            y = along * along + q * q * 2.0 * gamma_variate(0.5 * (n - 1.0));
            ts = sd * (y - n) / sqrt(2.0 * n);
        }
        if (v <= 0.0) { v = 0.0; stuck = KAPPA * s <= TAU0 + ts; }
    }
    finish(&gt);
    finish(&enc);
    clock_gettime(CLOCK_MONOTONIC, &t1);
    printf("%.17g %.6f %ld %ld %zu %.6f\n", phi, (double)n_stuck / (double)k_out, n_gt, n_enc, gt.bytes + enc.bytes,
           (t1.tv_sec - t0.tv_sec) + 1e-9 * (t1.tv_nsec - t0.tv_nsec));
    return 0;
}
