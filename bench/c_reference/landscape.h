/* The exact quenched landscape tau_s(phi) (N m) of shear_cell/plate/landscape.py, in C.
 *
 * A port, operation for operation, of `make_landscape` and `evaluate_slot` (see that module's
 * docstring for the construction): base grid of h0 = min(1e-2/a, 100) rad generated in order by
 * the exact OU update into a ring buffer; dyadic refinement by the exact OU bridge down to cells
 * of <= 1e-12 rad (at most 52 levels), linear below; every deviate from splitmix64 of (seed,
 * level, base index, index in the cell[, sub-stream]) -> 53-bit uniform -> Acklam's inverse
 * normal CDF (and Marsaglia-Tsang chi-square draws keyed the same way for the gamma law, whose
 * cells are stored as (p, q1, q2) in the plane of their two end vectors). Two cached descent
 * paths (slot 0: the integrator's steps, slot 1: output samples), each keeping the hash prefix
 * of every level of its base cell. The values are a pure function of (seed, angle): the same
 * as the Python module's, whatever the query order (test/test_c_reference_landscape.py).
 *
 * Differences that do not change any value: the ring grows (doubles) instead of reporting that
 * it is full, and a query outside the window returns NaN (the caller stops).
 */
#ifndef SHEAR_CELL_LANDSCAPE_H
#define SHEAR_CELL_LANDSCAPE_H

#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define LS_NONE 0
#define LS_OU 1
#define LS_GAMMA 2
#define LS_RING 4096
#define LS_FINEST 1e-12
#define LS_MAX_LEVELS 52
#define LS_SLOTS 2
#define LS_SUB_Z1 1u
#define LS_SUB_Z2 2u
#define LS_SUB_CHI 3u

typedef struct {
    int law, ncomp, depth;
    uint64_t seed;
    int64_t hi;                       /* furthest base node generated (-1: none) */
    int64_t keep;                     /* oldest base node a caller still needs (-1: none) */
    int64_t ci[LS_SLOTS], cj[LS_SLOTS];  /* per slot: cached base cell and dyadic index */
    double h0, origin, rho0, sd0, sigma, scale, offset, cells;
    double dof0, dofb, dofr, mt0d, mt0c, mtbd, mtbc, mtrd, mtrc;
    int rows;
    int64_t cap;
    double *base;                  /* rows x cap ring: X_i (ou); |X_i|, q1, q2 (gamma) */
    double cache[LS_SLOTS][LS_MAX_LEVELS + 1][3];
    double mc[LS_MAX_LEVELS + 1], sdl[LS_MAX_LEVELS + 1];
    uint64_t keys[LS_SLOTS][LS_MAX_LEVELS + 1];
} Landscape;

static inline uint64_t ls_mix(uint64_t z) {
    z += 0x9E3779B97F4A7C15ull;
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
}

static inline uint64_t ls_hash_key(uint64_t seed, uint64_t comp, int64_t i) {
    return ls_mix(ls_mix(seed ^ ls_mix(comp)) ^ (uint64_t)i);
}

static inline uint64_t ls_level_key(uint64_t key, int level) { return ls_mix(key ^ (uint64_t)level); }

static inline uint64_t ls_cell_key(uint64_t level_key, int64_t j) { return ls_mix(level_key ^ (uint64_t)j); }

static inline double ls_unit(uint64_t h) { return ((double)(h >> 11) + 0.5) * (1.0 / 9007199254740992.0); }

static inline double ls_ndtri(double p) { /* Acklam, the same coefficients and order as landscape._ndtri */
    if (p < 0.02425) {
        double q = sqrt(-2.0 * log(p));
        return ((((((-7.784894002430293e-03 * q - 3.223964580411365e-01) * q - 2.400758277161838e+00) * q
                   - 2.549732539343734e+00) * q + 4.374664141464968e+00) * q + 2.938163982698783e+00)
                / ((((7.784695709041462e-03 * q + 3.224671290700398e-01) * q + 2.445134137142996e+00) * q
                    + 3.754408661907416e+00) * q + 1.0));
    }
    if (p > 0.97575) {
        double q = sqrt(-2.0 * log1p(-p));
        return -((((((-7.784894002430293e-03 * q - 3.223964580411365e-01) * q - 2.400758277161838e+00) * q
                    - 2.549732539343734e+00) * q + 4.374664141464968e+00) * q + 2.938163982698783e+00)
                 / ((((7.784695709041462e-03 * q + 3.224671290700398e-01) * q + 2.445134137142996e+00) * q
                     + 3.754408661907416e+00) * q + 1.0));
    }
    double q = p - 0.5, r = q * q;
    return ((((((-3.969683028665376e+01 * r + 2.209460984245205e+02) * r - 2.759285104469687e+02) * r
               + 1.383577518672690e+02) * r - 3.066479806614716e+01) * r + 2.506628277459239e+00) * q
            / (((((-5.447609879822406e+01 * r + 1.615858368580409e+02) * r - 1.556989798598866e+02) * r
                 + 6.680131188771972e+01) * r - 1.328068155288572e+01) * r + 1.0));
}

static inline double ls_pre_normal(uint64_t pre) { return ls_ndtri(ls_unit(pre)); }

static inline double ls_pre_uniform(uint64_t pre, uint64_t sub) { return ls_unit(ls_mix(pre ^ sub)); }

static inline double ls_hash_normal(uint64_t seed, int64_t i) { /* (seed, comp 0, level 0, i, j 0) */
    return ls_pre_normal(ls_cell_key(ls_level_key(ls_hash_key(seed, 0, i), 0), 0));
}

static inline double ls_pre_chi_square(double dof, double d, double c, uint64_t pre) {
    if (dof < 0.5) return 0.0;
    if (dof < 1.5) {
        double z = ls_ndtri(ls_pre_uniform(pre, LS_SUB_CHI));
        return z * z;
    }
    for (unsigned attempt = 0; attempt < 64; ++attempt) {
        uint64_t sub = LS_SUB_CHI + 2u * attempt;
        double x = ls_ndtri(ls_pre_uniform(pre, sub));
        double w = 1.0 + c * x;
        if (w <= 0.0) continue;
        w = w * w * w;
        double u = ls_pre_uniform(pre, sub + 1u);
        double x2 = x * x;
        if (u < 1.0 - 0.0331 * x2 * x2 || log(u) < 0.5 * x2 + d * (1.0 - w + log(w))) return 2.0 * d * w;
    }
    return 2.0 * d;
}

static inline void ls_mt_constants(double dof, double *d, double *c) {
    if (dof < 1.5) { *d = 0.0; *c = 0.0; return; }
    *d = 0.5 * dof - 1.0 / 3.0;
    *c = 1.0 / sqrt(9.0 * *d);
}

/* law: "none" | "ou" | "gamma"; D (N^2 m^2/rad), a (1/rad), shape (gamma). Returns 0, or -1 on
 * bad parameters (the caller prints the usage). */
static int ls_init(Landscape *ls, const char *law, double D, double a, double shape, uint64_t seed) {
    memset(ls, 0, sizeof *ls);
    ls->seed = seed;
    ls->hi = -1;
    ls->keep = -1;
    for (int k = 0; k < LS_SLOTS; ++k) { ls->ci[k] = -1; ls->cj[k] = 0; }
    int id = strcmp(law, "ou") == 0 ? LS_OU : strcmp(law, "gamma") == 0 ? LS_GAMMA
           : strcmp(law, "none") == 0 ? LS_NONE : -1;
    if (id < 0 || !(D >= 0.0) || !isfinite(D)) return -1;
    if (id == LS_NONE || D == 0.0) { ls->law = LS_NONE; return 0; }
    if (!(a > 0.0) || !isfinite(a)) return -1;
    double var = D / a, b;
    if (id == LS_OU) {
        ls->ncomp = 1; b = a; ls->sigma = sqrt(var); ls->scale = 1.0; ls->offset = 0.0; ls->rows = 1;
    } else {
        double n2 = 2.0 * shape;
        if (!(isfinite(n2) && n2 >= 1.0 && fabs(n2 - round(n2)) < 1e-9)) return -1;
        ls->ncomp = (int)lround(n2);
        b = 0.5 * a; ls->sigma = 1.0; ls->rows = 3;
        ls->scale = sqrt(var / (2.0 * ls->ncomp));
        ls->offset = (double)ls->ncomp;
        ls->dof0 = ls->ncomp; ls->dofb = ls->ncomp - 1; ls->dofr = ls->ncomp - 2 > 0 ? ls->ncomp - 2 : 0;
        ls_mt_constants(ls->dof0, &ls->mt0d, &ls->mt0c);
        ls_mt_constants(ls->dofb, &ls->mtbd, &ls->mtbc);
        ls_mt_constants(ls->dofr, &ls->mtrd, &ls->mtrc);
    }
    ls->law = id;
    double h0 = fmin(1e-2 / a, 100.0);
    int depth = (int)ceil(log2(h0 / LS_FINEST));
    depth = depth < 0 ? 0 : depth > LS_MAX_LEVELS ? LS_MAX_LEVELS : depth;
    ls->depth = depth;
    ls->h0 = h0;
    ls->origin = -2.0 * h0;
    ls->rho0 = exp(-b * h0);
    ls->sd0 = ls->sigma * sqrt(-expm1(-2.0 * b * h0));
    ls->cells = ldexp(1.0, depth);
    for (int lev = 1; lev <= depth; ++lev) {
        double half = h0 / ldexp(1.0, lev);
        double rho = exp(-b * half), one_m = -expm1(-2.0 * b * half);
        ls->mc[lev] = rho / (1.0 + rho * rho);
        ls->sdl[lev] = ls->sigma * sqrt(one_m / (1.0 + rho * rho));
    }
    ls->cap = LS_RING;
    ls->base = calloc((size_t)ls->rows * (size_t)ls->cap, sizeof(double));
    return ls->base ? 0 : -1;
}

static void ls_free(Landscape *ls) { free(ls->base); ls->base = NULL; }

/* twice the ring, every stored node kept (landscape.grow_ring) */
static void ls_grow(Landscape *ls) {
    int64_t cap = ls->cap, cap2 = 2 * cap;
    double *nb = calloc((size_t)ls->rows * (size_t)cap2, sizeof(double));
    if (!nb) abort();
    for (int64_t i = ls->hi - cap + 1 > 0 ? ls->hi - cap + 1 : 0; i <= ls->hi; ++i)
        for (int r = 0; r < ls->rows; ++r) nb[r * cap2 + i % cap2] = ls->base[r * cap + i % cap];
    free(ls->base);
    ls->base = nb;
    ls->cap = cap2;
}

/* base nodes up to `upto` (landscape._ensure_base) */
static void ls_ensure_base(Landscape *ls, int64_t upto) {
    while (ls->hi < upto) {
        int64_t j = ls->hi + 1;
        if (ls->keep >= 0 && ls->keep <= j - ls->cap) ls_grow(ls);
        int64_t cap = ls->cap;
        double *b0 = ls->base;
        if (ls->law == LS_OU) {
            if (j == 0) b0[0] = ls->sigma * ls_hash_normal(ls->seed, 0);
            else b0[j % cap] = ls->rho0 * b0[(j - 1) % cap] + ls->sd0 * ls_hash_normal(ls->seed, j);
        } else {
            double *b1 = b0 + cap, *b2 = b0 + 2 * cap;
            uint64_t pre = ls_cell_key(ls_level_key(ls_hash_key(ls->seed, 0, j), 0), 0);
            if (j == 0) {
                b0[0] = sqrt(ls_pre_chi_square(ls->dof0, ls->mt0d, ls->mt0c, pre));
            } else {
                double r = b0[(j - 1) % cap];
                double q1 = ls->rho0 * r + ls->sd0 * ls_ndtri(ls_pre_uniform(pre, LS_SUB_Z1));
                double q2 = ls->sd0 * sqrt(ls_pre_chi_square(ls->dofb, ls->mtbd, ls->mtbc, pre));
                b1[(j - 1) % cap] = q1;
                b2[(j - 1) % cap] = q2;
                b0[j % cap] = sqrt(q1 * q1 + q2 * q2);
            }
        }
        ls->hi = j;
    }
}

static inline void ls_refine_ou(Landscape *ls, int slot, int start, int64_t jl) {
    double (*cache)[3] = ls->cache[slot];
    const uint64_t *keys = ls->keys[slot];
    int depth = ls->depth;
    double xl = cache[start][0], xr = cache[start][1];
    for (int lev = start + 1; lev <= depth; ++lev) {
        int64_t parent = jl >> (depth - lev + 1);
        int64_t right = (jl >> (depth - lev)) & 1;
        double xm = ls->mc[lev] * (xl + xr) + ls->sdl[lev] * ls_pre_normal(ls_cell_key(keys[lev], parent));
        xl = right == 1 ? xm : xl;
        xr = right == 1 ? xr : xm;
        cache[lev][0] = xl;
        cache[lev][1] = xr;
    }
}

static inline void ls_refine_gamma(Landscape *ls, int slot, int start, int64_t jl) {
    double (*cache)[3] = ls->cache[slot];
    const uint64_t *keys = ls->keys[slot];
    int depth = ls->depth, ncomp = ls->ncomp;
    double p = cache[start][0], q1 = cache[start][1], q2 = cache[start][2];
    for (int lev = start + 1; lev <= depth; ++lev) {
        int64_t parent = jl >> (depth - lev + 1);
        int64_t right = (jl >> (depth - lev)) & 1;
        double mc = ls->mc[lev], sd = ls->sdl[lev];
        uint64_t pre = ls_cell_key(keys[lev], parent);
        double z1 = ls_ndtri(ls_pre_uniform(pre, LS_SUB_Z1));
        double z2 = ncomp >= 2 ? ls_ndtri(ls_pre_uniform(pre, LS_SUB_Z2)) : 0.0;
        double m1 = mc * (p + q1) + sd * z1;
        double m2 = mc * q2 + sd * z2;
        double m3 = sd * sqrt(ls_pre_chi_square(ls->dofr, ls->mtrd, ls->mtrc, pre));
        if (right == 0) {
            q1 = m1;
            q2 = sqrt(m2 * m2 + m3 * m3);
        } else {
            double nm = sqrt(m1 * m1 + m2 * m2 + m3 * m3), dot, cross;
            if (nm > 0.0) {
                dot = (q1 * m1 + q2 * m2) / nm;
                double cr = q1 * m2 - q2 * m1, a2 = q2 * m3, b2 = q1 * m3;
                cross = sqrt(a2 * a2 + b2 * b2 + cr * cr) / nm;
            } else {
                dot = sqrt(q1 * q1 + q2 * q2);
                cross = 0.0;
            }
            p = nm;
            q1 = dot;
            q2 = cross;
        }
        cache[lev][0] = p;
        cache[lev][1] = q1;
        cache[lev][2] = q2;
    }
}

/* tau_s(phi) (N m) on descent path `slot`; NaN outside the stored window (landscape.evaluate_slot) */
static inline double ls_eval(Landscape *ls, double phi, int slot) {
    int law = ls->law;
    if (law == LS_NONE) return 0.0;
    int depth = ls->depth;
    double u = (phi - ls->origin) / ls->h0;
    if (!(u >= 0.0)) return NAN;
    double fi = floor(u);
    int64_t i = (int64_t)fi;
    double frac = u - fi, scaled = frac * ls->cells, fj = floor(scaled);
    int64_t jl = (int64_t)fj;
    double rem = scaled - fj;
    int64_t top = (int64_t)1 << depth;
    if (jl >= top) { jl = top - 1; rem = 1.0; }
    double (*cache)[3] = ls->cache[slot];
    int start = 0;
    if (i == ls->ci[slot]) {
        uint64_t diff = (uint64_t)(jl ^ ls->cj[slot]);
        start = diff > 0 ? depth - (64 - __builtin_clzll(diff)) : depth;
    } else {
        if (i + 1 > ls->hi) ls_ensure_base(ls, i + 1);
        int64_t cap = ls->cap;
        if (i < ls->hi - cap + 1) return NAN;
        const double *b0 = ls->base;
        if (law == LS_OU) {
            cache[0][0] = b0[i % cap];
            cache[0][1] = b0[(i + 1) % cap];
        } else {
            cache[0][0] = b0[i % cap];
            cache[0][1] = b0[cap + i % cap];
            cache[0][2] = b0[2 * cap + i % cap];
        }
        uint64_t key = ls_hash_key(ls->seed, 0, i);
        for (int lev = 1; lev <= depth; ++lev) ls->keys[slot][lev] = ls_level_key(key, lev);
    }
    if (law == LS_OU) ls_refine_ou(ls, slot, start, jl);
    else ls_refine_gamma(ls, slot, start, jl);
    ls->ci[slot] = i;
    ls->cj[slot] = jl;
    if (law == LS_OU) {
        double xl = cache[depth][0];
        return xl + rem * (cache[depth][1] - xl);
    }
    double p = cache[depth][0];
    double x1 = p + rem * (cache[depth][1] - p), x2 = rem * cache[depth][2];
    return ls->scale * (x1 * x1 + x2 * x2 - ls->offset);
}

/* no query will go below phi (rad) until the next call (landscape.keep_from) */
static inline void ls_keep_from(Landscape *ls, double phi) {
    if (ls->law != LS_NONE) ls->keep = (int64_t)floor((phi - ls->origin) / ls->h0);
}

#endif
