#include "kb_geometry.h"
#include "kb_error.h"

#include <math.h>

kb_geometry kb_geometry_default(void)
{
    kb_geometry g = {KB_GEOMETRY_AC_DEFAULT, KB_GEOMETRY_AB_DEFAULT};
    return g;
}

int kb_geometry_check(const kb_geometry *g)
{
    if (!isfinite(g->ac) || !isfinite(g->ab) || g->ac <= 0 || g->ab <= 0)
        return kb_error(KB_ERANGE, "geometry: lengths must be positive and finite (ac = %g m, ab = %g m)",
                        g->ac, g->ab);
    if (g->ac >= g->ab)
        return kb_error(KB_ERANGE, "geometry: ac (%g m) must be shorter than ab (%g m)", g->ac, g->ab);
    return KB_OK;
}

/* Law of cosines, with the square root that thesis Eq. 4.1 lacks (erratum). */
double kb_geometry_bc(const kb_geometry *g, double alpha)
{
    return sqrt(g->ac * g->ac + g->ab * g->ab - 2.0 * g->ac * g->ab * cos(alpha));
}

double kb_geometry_dbc_dalpha(const kb_geometry *g, double alpha)
{
    return g->ac * g->ab * sin(alpha) / kb_geometry_bc(g, alpha);
}

double kb_geometry_x(const kb_geometry *g, double theta)
{
    return kb_geometry_bc(g, theta + M_PI_2) - kb_geometry_bc(g, M_PI_2);
}

double kb_geometry_dx_dtheta(const kb_geometry *g, double theta)
{
    return kb_geometry_dbc_dalpha(g, theta + M_PI_2);
}

/* Closed-form inverse of the law of cosines: cos(alpha) = (ac² + ab² − bc²)/(2·ac·ab). */
int kb_geometry_theta(const kb_geometry *g, double x, double *theta)
{
    double bc = x + kb_geometry_bc(g, M_PI_2);
    double c = (g->ac * g->ac + g->ab * g->ab - bc * bc) / (2.0 * g->ac * g->ab);
    if (!isfinite(c) || c < -1.0 || c > 1.0)
        return kb_error(KB_ERANGE, "geometry: displacement %g m is not reachable", x);
    *theta = acos(c) - M_PI_2;
    return KB_OK;
}

double kb_geometry_moment(const kb_geometry *g, double theta, double force)
{
    return -force * kb_geometry_dbc_dalpha(g, theta + M_PI_2);
}
