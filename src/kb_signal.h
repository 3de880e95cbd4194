/* kb_signal.h — velocity and acceleration from measured position.
 *
 * Method: Savitzky–Golay smoothing, i.e. a local least-squares polynomial of degree
 * `order` fitted in time over 2·half_window + 1 samples around each sample (the window
 * slides inwards at the ends, and is fitted in the actual sample times where the
 * spacing is not uniform, e.g. next to a gap in the recording); value, first and
 * second derivative of that polynomial at the sample are the smoothed position, the
 * velocity and the acceleration. The polynomial weights come from LAPACK (dgels).
 *
 * Why not central differences: their O(h²·x''') error is a bias exactly where the
 * cylinder switches, and such artifacts masquerade as force_lag and inertia (SPEC §9).
 * The defaults (degree 8, half window 7: 15 samples, 41 ms at the frame rate) keep the
 * velocity's error below 1e-8 of its amplitude at 5 Hz, 4e-7 at 10 Hz, 1e-4 at 20 Hz
 * and 0.2 % at 30 Hz (central differences: 0.13 %, 0.5 %, 2 %, 4.5 %), i.e. faithful
 * through the gait harmonics and the servo's ≈ 30 Hz bandwidth that shapes the
 * measured motion, while white position noise of 1 µm RMS becomes 1.5e-4 m/s of
 * velocity noise (central differences: 2.5e-4) — 8 % of the flexion switch scale
 * v0 = 2 mm/s. Chosen on the frame emulator's clean world (thesis profiles, 30 Hz
 * servo, no noise), where the 4-phase fit's residual is what the velocity estimate
 * leaves: 0.65 N RMSE (degree 6 over the same window: 2.2 N; central differences:
 * 1.3 N), and with 1 µm position noise added 2.15 N (2.6 N; 3.6 N). Measured in
 * tests/test_signal.c; see kneebench-identify(1).
 */
#ifndef KB_SIGNAL_H
#define KB_SIGNAL_H

#include <stddef.h>

#ifdef __cplusplus
extern "C" {
#endif

typedef struct kb_sg_params {
    int order;       /* polynomial degree, 1..8 (>= 2 for acceleration) */
    int half_window; /* samples either side, >= 1, window 2·half_window + 1 > order */
} kb_sg_params;

#define KB_SG_ORDER_DEFAULT 8
#define KB_SG_HALF_WINDOW_DEFAULT 7

kb_sg_params kb_sg_default(void);
int kb_sg_check(const kb_sg_params *p);

/* Smoothed position xs, velocity v and acceleration a (each of length n; any may be
 * NULL) of the samples x[0..n-1] taken at times t (strictly increasing) or, with t
 * NULL, at uniform spacing dt > 0. Windows shorter than the run when n is small
 * (at least order + 1 samples). KB_EINVAL for bad arguments, KB_ENUMERIC for a
 * non-finite sample or time, KB_ENOMEM. */
int kb_signal_sg(size_t n, const double *t, double dt, const double *x, const kb_sg_params *p,
                 double *xs, double *v, double *a);

/* Central differences (one-sided at the ends, exact for parabolas on non-uniform
 * spacing): the naive estimate, kept for comparison and for tests that show its
 * artifacts. v or a may be NULL; n >= 3. */
int kb_signal_central(size_t n, const double *t, double dt, const double *x, double *v, double *a);

#ifdef __cplusplus
}
#endif
#endif
