/* The compute + I/O limit of `shear-cell simulate`: the same scene, the same step, the same
 * samples written, in plain C (gcc -O2), as raw binary.
 *
 * Model (physics.md): I phi'' = kappa s - tau_d(phi') - tau_s(phi), s' = omega_D - phi', phi' >= 0,
 * log friction tau_d(v) = tau0 + gamma (v - 2 omega0 ln(1 + v/omega0)), constant drive; stick
 * while kappa s <= tau0 + tau_s (detach as soon as it is exceeded). Two landscape modes:
 *
 * exact (default; the same model as shear_cell): tau_s is the exact quenched landscape of
 *   shear_cell/plate/landscape.py (landscape.h, a port that gives the same values), and the loop
 *   is a port of shear_cell/plate/kernels.py `advance` for rk4: a stick costs O(1) (closed-form
 *   detachment time), a slip is stepped by rk4 of step dt from its detachment with the landscape
 *   queried at every stage (stage 1 reuses tau_s at the step's start, stages 2-4 query slot 0), a
 *   step ending with v < 0 is shortened to the stop (Illinois regula falsi, |v| < 1e-13 rad/s),
 *   and an output sample k/output_rate inside a step is the scheme's own step from the step's
 *   start to it (landscape slot 1), clamped between the step's ends. Sample values equal the
 *   Simulator's to rounding (test/test_c_reference_landscape.py).
 * markov (a different model: a lower bound on the cost): fixed-step RK4 from t = 0 through slips
 *   and sticks (a stop inside a step is clamped to v = 0 at its end), tau_s held for all four
 *   stages and updated after each step by one forward Markov draw over the step's angle
 *   increment h (so tau_s at an angle depends on the step sequence, which physics.md forbids):
 *     ou:    tau_s <- tau_s e^{-a h} + sqrt(D/a (1 - e^{-2 a h})) N(0,1)
 *     gamma: |X|^2 of an n = 2 shape dimensional OU vector of rate a/2 (one normal along X and a
 *            chi-square(n - 1) for the rest: exact in law, the same cost for every shape),
 *            tau_s = sqrt(D/a) (|X|^2 - n) / sqrt(2 n).
 *   The output and encoder rates must divide 1/dt there (samples fall on steps).
 *
 * Output, as `shear-cell simulate` records it: every output sample k/output_rate whose index is a
 * multiple of GT_EVERY goes to GT_FILE (12 doubles: t, theta_D, s, phi, omega_D, omega_D - v, v,
 * kappa s, kappa s, tau, tau_d, tau_s: the ground-truth joint states and friction), and every
 * encoder sample k/encoder_rate to ENC_FILE (3 doubles: t, floor-quantized theta_D and phi;
 * exact mode: ENCODER_RATE must equal OUTPUT_RATE, the encoder samples being the output samples);
 * "-" writes nothing.
 *
 * Usage: simulate DURATION DT KAPPA INERTIA OMEGA TAU0 GAMMA OMEGA0 LAW(none|ou|gamma) D A SHAPE
 *                 OUTPUT_RATE GT_EVERY ENCODER_RATE RESOLUTION SEED GT_FILE ENC_FILE [exact|markov]
 * Prints: "phi_end stuck_fraction gt_samples enc_samples bytes seconds slips" (seconds: CPU work +
 * writes; slips: detachments that moved the plate, exact mode only, -1 in markov mode).
 *
 *        simulate --landscape LAW D A SHAPE SEED SLOTS < angles > values
 * evaluates tau_s (N m) at the angles (rad; raw float64 on stdin, in order) to raw float64 on
 * stdout, on descent path 0 (SLOTS "0"), 1 ("1") or alternately 0, 1, 0, ... ("alt"); a query
 * outside the stored window gives NaN.
 */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "landscape.h"

static double KAPPA, INERTIA, OMEGA, TAU0, GAM, W0;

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

static double seconds_since(const struct timespec *t0) {
    struct timespec t1;
    clock_gettime(CLOCK_MONOTONIC, &t1);
    return (t1.tv_sec - t0->tv_sec) + 1e-9 * (t1.tv_nsec - t0->tv_nsec);
}

typedef struct {
    double duration, dt, out_rate, enc_rate, res;
    long gt_every;
    const char *law;
    double D, a, shape;
    uint64_t seed;
    Out gt, enc;
} Run;

/* ------------------------------------------------------------------ markov: a different model */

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

static double tau_d(double v) { return v > 0.0 ? TAU0 + GAM * (v - 2.0 * W0 * log1p(v / W0)) : TAU0; }

static double accel(double s, double v, double ts) { return (KAPPA * s - tau_d(v) - ts) / INERTIA; }

static int run_markov(Run *r) {
    double duration = r->duration, dt = r->dt, out_rate = r->out_rate, enc_rate = r->enc_rate, res = r->res;
    double D = r->D, a = r->a, shape = r->shape;
    long gt_every = r->gt_every;
    uint64_t seed = r->seed;
    long out_steps = lround(1.0 / (out_rate * dt)), enc_steps = lround(1.0 / (enc_rate * dt));
    if (out_steps < 1 || enc_steps < 1 || fabs(out_steps * out_rate * dt - 1.0) > 1e-9
        || fabs(enc_steps * enc_rate * dt - 1.0) > 1e-9) {
        fprintf(stderr, "markov mode: output and encoder rates must divide 1/dt\n");
        return 2;
    }
    for (int i = 0; i < 4; ++i) { seed += 0x9E3779B97F4A7C15ull; uint64_t z = seed;
        z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull; z = (z ^ (z >> 27)) * 0x94D049BB133111EBull; rng[i] = z ^ (z >> 31); }
    int kind = strcmp(r->law, "ou") == 0 ? 1 : strcmp(r->law, "gamma") == 0 ? 2 : 0;
    double n = 2.0 * shape, sd = sqrt(D / a), y = n;  /* gamma: y = |X|^2, stationary start at its mean */
    double ts = 0.0;
    if (kind == 1) ts = sd * normal();
    if (kind == 2) { y = 2.0 * gamma_variate(0.5 * n); ts = sd * (y - n) / sqrt(2.0 * n); }
    Out *gtp = &r->gt, *encp = &r->enc;
    struct timespec t0;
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
                put(gtp, rec, 12); ++n_gt;
            }
            ++k_out;
        }
        if (i % enc_steps == 0) {
            double rec[3] = {i * dt, res > 0 ? floor(theta / res) * res : theta, res > 0 ? floor(phi / res) * res : phi};
            put(encp, rec, 3); ++n_enc;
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
    finish(&r->gt);
    finish(&r->enc);
    printf("%.17g %.6f %ld %ld %zu %.6f -1\n", phi, (double)n_stuck / (double)k_out, n_gt, n_enc,
           r->gt.bytes + r->enc.bytes, seconds_since(&t0));
    return 0;
}

/* ------------------------------------------------------------------ exact: the same model */

#define V_TOL 1e-13     /* rad/s, |v| at a located stop (kernels.V_TOL) */
#define MAX_ROOT_IT 200 /* kernels.MAX_ROOT_IT */

static double INV_I;

/* kernels._td, log law */
static inline double td_log(double v) {
    if (v >= 0.0) return TAU0 + GAM * (v - 2.0 * W0 * log1p(v / W0));
    return TAU0 - GAM * v;
}

/* kernels.slip_step for rk4 at constant drive (omega_D = OMEGA, its integral over h is h OMEGA):
 * ts0 is tau_s at the step's start (stage 1), stages 2-4 query descent path `slot`; a trial stage
 * with v < 0 moves the plate at max(v, 0) */
static inline void rk4_step(Landscape *ls, double h, double s, double phi, double v, double ts0, int slot,
                            double *s1, double *phi1, double *v1) {
    int noisy = ls->law != LS_NONE;
    double w = OMEGA, ts = ts0;
    double k1p = v > 0.0 ? v : 0.0, k1s = w - k1p;
    double k1v = (KAPPA * s - td_log(v) - ts) * INV_I;
    double s2 = s + 0.5 * h * k1s, p2 = phi + 0.5 * h * k1p, v2 = v + 0.5 * h * k1v;
    double k2p = v2 > 0.0 ? v2 : 0.0, k2s = w - k2p;
    if (noisy) ts = ls_eval(ls, p2, slot);
    double k2v = (KAPPA * s2 - td_log(v2) - ts) * INV_I;
    double s3 = s + 0.5 * h * k2s, p3 = phi + 0.5 * h * k2p, v3 = v + 0.5 * h * k2v;
    double k3p = v3 > 0.0 ? v3 : 0.0, k3s = w - k3p;
    if (noisy) ts = ls_eval(ls, p3, slot);
    double k3v = (KAPPA * s3 - td_log(v3) - ts) * INV_I;
    double s4 = s + h * k3s, p4 = phi + h * k3p, v4 = v + h * k3v;
    double k4p = v4 > 0.0 ? v4 : 0.0, k4s = w - k4p;
    if (noisy) ts = ls_eval(ls, p4, slot);
    double k4v = (KAPPA * s4 - td_log(v4) - ts) * INV_I;
    double c = h / 6.0;
    *s1 = s + c * (k1s + 2.0 * k2s + 2.0 * k3s + k4s);
    *phi1 = phi + c * (k1p + 2.0 * k2p + 2.0 * k3p + k4p);
    *v1 = v + c * (k1v + 2.0 * k2v + 2.0 * k3v + k4v);
}

/* kernels._locate_stop: step length x in [0, h] at which the end velocity is 0 (Illinois regula
 * falsi, bisection every fourth iteration and when the secant leaves the bracket) */
static double locate_stop(Landscape *ls, double h, double s, double phi, double v, double v_end, double ts0,
                          double *s1o, double *p1o, double *v1o) {
    double lo = 0.0, glo = v, s_lo = s, p_lo = phi, hi = h, ghi = v_end;
    int side = 0;
    for (int it = 0; it < MAX_ROOT_IT; ++it) {
        double x;
        if (it % 4 == 3) {
            x = 0.5 * (lo + hi);
        } else {
            x = (lo * ghi - hi * glo) / (ghi - glo);
            if (!(lo < x && x < hi)) x = 0.5 * (lo + hi);
        }
        if (!(lo < x && x < hi)) break;
        double s1, p1, g;
        rk4_step(ls, x, s, phi, v, ts0, 0, &s1, &p1, &g);
        if (0.0 <= g && g < V_TOL) { *s1o = s1; *p1o = p1; *v1o = g; return x; }
        if (g > 0.0) {
            lo = x; glo = g; s_lo = s1; p_lo = p1;
            if (side == 1) ghi *= 0.5;
            side = 1;
        } else {
            hi = x; ghi = g;
            if (side == -1) glo *= 0.5;
            side = -1;
        }
    }
    *s1o = s_lo; *p1o = p_lo; *v1o = glo;
    return lo;
}

typedef struct { long n_stuck, n_gt, n_enc; } Counts;

/* kernels._emit, then the ground-truth record (every GT_EVERY-th sample) and the encoder record */
static inline void emit(Run *r, Counts *c, long k, double t, double s, double phi, double v, int stuck, double ts) {
    double theta = t * OMEGA, spring = KAPPA * s, td = stuck ? spring - ts : td_log(v);
    if (stuck) ++c->n_stuck;
    if (k % r->gt_every == 0) {
        double rec[12] = {t, theta, s, phi, OMEGA, OMEGA - v, v, spring, spring, td + ts, td, ts};
        put(&r->gt, rec, 12); ++c->n_gt;
    }
    double res = r->res;
    double rec[3] = {t, res > 0 ? floor(theta / res) * res : theta, res > 0 ? floor(phi / res) * res : phi};
    put(&r->enc, rec, 3); ++c->n_enc;
}

/* kernels.advance for rk4 at constant drive, from the Simulator's initial state (t = 0, stretch
 * 0, phi 0, stuck) through the samples 0 .. k1 of Simulator.run(duration) */
static int run_exact(Run *r) {
    if (r->enc_rate != r->out_rate) {
        fprintf(stderr, "exact mode: ENCODER_RATE must equal OUTPUT_RATE (got %g and %g Hz)\n", r->enc_rate, r->out_rate);
        return 2;
    }
    if (!(OMEGA > 0.0) || !(INERTIA > 0.0) || !(r->dt > 0.0) || !(r->out_rate > 0.0) || r->gt_every < 1) {
        fprintf(stderr, "exact mode: needs OMEGA > 0, INERTIA > 0, DT > 0, OUTPUT_RATE > 0, GT_EVERY >= 1\n");
        return 2;
    }
    struct timespec t0;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    Landscape ls;
    if (ls_init(&ls, r->law, r->D, r->a, r->shape, r->seed) != 0) {
        fprintf(stderr, "exact mode: bad landscape (LAW %s, D %g, A %g, SHAPE %g)\n", r->law, r->D, r->a, r->shape);
        return 2;
    }
    INV_I = 1.0 / INERTIA;
    const double period = 1.0 / r->out_rate, dt = r->dt, w = OMEGA;
    const double tau_thr = TAU0 + GAM * (0.0 - 2.0 * W0 * log1p(0.0 / W0));  /* tau_d(0), no static excess */
    long k1 = (long)floor(r->duration / period);
    while ((double)(k1 + 1) * period <= r->duration) ++k1;
    while (k1 >= 0 && (double)k1 * period > r->duration) --k1;
    double t = 0.0, s = 0.0, phi = 0.0, v = 0.0, t_ref = 0.0, s_ref = 0.0, t_det = -1.0, ts = 0.0;
    int stuck = 1, fresh = 0, status = 0;
    long k = 0, slips = 0;
    Counts c = {0, 0, 0};
    while (k <= k1) {
        double t_s = (double)k * period;
        if (stuck) {
            if (t_det < 0.0) {  /* once per stick: closed-form detachment (drive.reach_time) */
                ts = ls_eval(&ls, phi, 0);
                if (isnan(ts)) { status = 1; break; }
                double need = (tau_thr + ts) / KAPPA - s_ref;
                double rt = need <= 0.0 ? t_ref : t_ref + 2.0 * need / (w + sqrt(w * w));
                t_det = rt > t ? rt : t;
            }
            if (t_det >= t_s) {
                s = s_ref + (t_s - t_ref) * w;
                t = t_s;
                emit(r, &c, k, t, s, phi, 0.0, 1, ts);
                ++k;
                continue;
            }
            s = s_ref + (t_det - t_ref) * w;
            t = t_det;
            t_det = -1.0;
            v = 0.0;
            stuck = 0;
            fresh = 1;
            continue;
        }
        if (t == t_s) {
            ts = ls_eval(&ls, phi, 0);
            emit(r, &c, k, t, s, phi, v, 0, ts);
            ++k;
            continue;
        }
        double t_end = t + dt, h = t_end - t;
        ls_keep_from(&ls, phi);
        double ts0 = ls_eval(&ls, phi, 0), s1, p1, v1;
        rk4_step(&ls, h, s, phi, v, ts0, 0, &s1, &p1, &v1);
        int stop = 0, held = 0;
        if (!(v1 >= 0.0)) {
            if (isnan(v1) || isnan(s1) || isnan(p1)) { status = isnan(ts0) ? 1 : 2; break; }
            stop = 1;
            double x = locate_stop(&ls, h, s, phi, v, v1, ts0, &s1, &p1, &v1);
            if (x > 0.0) {
                t_end = t + x;
            } else {  /* a barrier right ahead: stuck for this step */
                held = 1;
                s1 = s + (t_end - t) * w;
                p1 = phi;
            }
            v1 = 0.0;
        } else if (!(isfinite(s1) && isfinite(p1) && v1 < INFINITY)) {
            status = 2;
            break;
        }
        double p_prev = phi;  /* samples inside (t, t_end): the scheme's own step to the sample */
        while (k <= k1 && (double)k * period < t_end) {
            double t_k = (double)k * period;
            if (held) {
                ts = ts0;
                emit(r, &c, k, t_k, s + (t_k - t) * w, phi, 0.0, 1, ts);
            } else {
                double sp, pp, vp;
                rk4_step(&ls, t_k - t, s, phi, v, ts0, 1, &sp, &pp, &vp);
                if (!(vp >= 0.0)) vp = 0.0;
                double pc = pp > p_prev ? pp : p_prev;
                pc = pc < p1 ? pc : p1;
                sp += pp - pc;
                pp = pc;
                p_prev = pc;
                ts = ls_eval(&ls, pp, 1);
                emit(r, &c, k, t_k, sp, pp, vp, 0, ts);
            }
            ++k;
        }
        if (k > k1 && (double)k1 * period < t_end) break;  /* the run ends inside this step */
        if (fresh && !held) ++slips;
        t = t_end;
        s = s1;
        phi = p1;
        v = v1;
        fresh = 0;
        if (stop) { stuck = 1; t_ref = t; s_ref = s; }
    }
    finish(&r->gt);
    finish(&r->enc);
    ls_free(&ls);
    if (status) {
        fprintf(stderr, "exact mode: %s near t = %.17g s\n",
                status == 1 ? "the plate left the landscape window" : "the state stopped being finite", t);
        return 3;
    }
    printf("%.17g %.6f %ld %ld %zu %.6f %ld\n", phi, (double)c.n_stuck / (double)(k1 + 1), c.n_gt, c.n_enc,
           r->gt.bytes + r->enc.bytes, seconds_since(&t0), slips);
    return 0;
}

/* ------------------------------------------------------------------ landscape queries (tests) */

static int landscape_mode(int argc, char **argv) {
    if (argc != 8) { fprintf(stderr, "usage: simulate --landscape LAW D A SHAPE SEED 0|1|alt\n"); return 2; }
    Landscape ls;
    if (ls_init(&ls, argv[2], atof(argv[3]), atof(argv[4]), atof(argv[5]), strtoull(argv[6], NULL, 10)) != 0) {
        fprintf(stderr, "bad landscape parameters\n");
        return 2;
    }
    int alt = strcmp(argv[7], "alt") == 0, slot = alt ? 0 : atoi(argv[7]);
    if (slot < 0 || slot >= LS_SLOTS) { fprintf(stderr, "SLOTS must be 0, 1 or alt\n"); return 2; }
    static double in[4096], out[4096];
    size_t n;
    long k = 0;
    while ((n = fread(in, sizeof(double), 4096, stdin)) > 0) {
        for (size_t i = 0; i < n; ++i, ++k) out[i] = ls_eval(&ls, in[i], alt ? (int)(k & 1) : slot);
        fwrite(out, sizeof(double), n, stdout);
    }
    ls_free(&ls);
    return 0;
}

int main(int argc, char **argv) {
    if (argc > 1 && strcmp(argv[1], "--landscape") == 0) return landscape_mode(argc, argv);
    if (argc != 20 && argc != 21) { fprintf(stderr, "usage: see the comment at the top of simulate.c\n"); return 2; }
    const char *mode = argc == 21 ? argv[20] : "exact";
    int markov = strcmp(mode, "markov") == 0;
    if (!markov && strcmp(mode, "exact") != 0) { fprintf(stderr, "mode must be exact or markov, not %s\n", mode); return 2; }
    Run r;
    r.duration = atof(argv[1]); r.dt = atof(argv[2]);
    KAPPA = atof(argv[3]); INERTIA = atof(argv[4]); OMEGA = atof(argv[5]);
    TAU0 = atof(argv[6]); GAM = atof(argv[7]); W0 = atof(argv[8]);
    r.law = argv[9];
    r.D = atof(argv[10]); r.a = atof(argv[11]); r.shape = atof(argv[12]);
    r.out_rate = atof(argv[13]);
    r.gt_every = atol(argv[14]);
    r.enc_rate = atof(argv[15]); r.res = atof(argv[16]);
    r.seed = strtoull(argv[17], NULL, 10);
    r.gt = open_out(argv[18]);
    r.enc = open_out(argv[19]);
    return markov ? run_markov(&r) : run_exact(&r);
}
