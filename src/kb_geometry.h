/* kb_geometry.h — knee frame geometry: knee angle <-> piston displacement
 * (thesis Eq. 4.1 corrected, 5.2–5.6; SPEC §2).
 *
 * Angles here are radians. theta is knee flexion (0 = full extension), alpha = theta
 * + pi/2. x = bc(theta) - bc(0): zero at full extension, growing with flexion.
 */
#ifndef KB_GEOMETRY_H
#define KB_GEOMETRY_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct kb_geometry {
    double ac; /* moment arm [m] */
    double ab; /* knee axis to cylinder base pivot [m] */
} kb_geometry;

#define KB_GEOMETRY_AC_DEFAULT 0.030
#define KB_GEOMETRY_AB_DEFAULT 0.150

/* Default geometry (documented assumption, SPEC §2). */
kb_geometry kb_geometry_default(void);

/* KB_OK when both lengths are positive, finite and ac < ab; KB_ERANGE otherwise. */
int kb_geometry_check(const kb_geometry *g);

/* Cylinder length bc(alpha) (Eq. 5.4) and its derivative dbc/dalpha (Eq. 5.5). */
double kb_geometry_bc(const kb_geometry *g, double alpha);
double kb_geometry_dbc_dalpha(const kb_geometry *g, double alpha);

/* Piston displacement for a knee flexion angle theta [rad]. */
double kb_geometry_x(const kb_geometry *g, double theta);

/* Inverse: knee angle for a displacement x. bc is monotone in alpha only on (0, pi),
 * so the answer is the unique theta in (-pi/2, pi/2) with that x. Returns KB_ERANGE
 * when x is not reachable. */
int kb_geometry_theta(const kb_geometry *g, double x, double *theta);

/* dx/dtheta at theta (equals dbc/dalpha at alpha = theta + pi/2). */
double kb_geometry_dx_dtheta(const kb_geometry *g, double theta);

/* Knee moment from cylinder force at knee angle theta: M = -F * dbc/dalpha (Eq. 5.6).
 * With F > 0 resisting flexion, M < 0: an extension moment. */
double kb_geometry_moment(const kb_geometry *g, double theta, double force);

#ifdef __cplusplus
}
#endif
#endif
