/* Geometry (SPEC §2): round trip theta -> x -> theta, dbc/dalpha against a finite
 * difference, stroke over the Winter range, and the sign of the knee moment. */
#include "kb_error.h"
#include "kb_geometry.h"
#include "kb_test.h"

int main(void)
{
    kb_geometry g = kb_geometry_default();
    KB_CHECK(kb_geometry_check(&g) == KB_OK, "default geometry valid");

    /* Round trip over −20…89.5°: bc(alpha) is monotone only for alpha in (0, pi), so
     * x determines theta uniquely for theta in (−90°, 90°) — past that the piston
     * comes back and two knee angles share one displacement. */
    double worst = 0;
    for (double deg = -20; deg <= 89.5; deg += 0.5) {
        double th = deg * M_PI / 180, back;
        int rc = kb_geometry_theta(&g, kb_geometry_x(&g, th), &back);
        KB_CHECK(rc == KB_OK, "inverse exists at %g deg", deg);
        if (fabs(back - th) > worst)
            worst = fabs(back - th);
    }
    KB_CHECK_CLOSE(worst, 0, 1e-9, "theta -> x -> theta round trip [rad]");

    /* dbc/dalpha against a central difference; h chosen so truncation (~h²) and
     * rounding (~eps/h) errors are both below 1e-8 m/rad. */
    for (double a = 0.2; a < 3.0; a += 0.3) {
        double h = 1e-5;
        double fd = (kb_geometry_bc(&g, a + h) - kb_geometry_bc(&g, a - h)) / (2 * h);
        KB_CHECK_CLOSE(kb_geometry_dbc_dalpha(&g, a), fd, 1e-8, "dbc/dalpha vs finite difference");
    }

    KB_CHECK_CLOSE(kb_geometry_x(&g, 0), 0, 1e-15, "x = 0 at full extension");
    KB_CHECK(kb_geometry_x(&g, 0.3) > 0, "x grows with flexion");
    /* SPEC §2: with the default geometry the stroke over 0–57° is about 23 mm. */
    KB_CHECK_CLOSE(kb_geometry_x(&g, 57 * M_PI / 180), 0.023, 0.0015, "stroke 0-57 deg [m]");

    /* A force resisting flexion (F > 0) gives an extension moment (M < 0) in flexion. */
    KB_CHECK(kb_geometry_moment(&g, 0.5, 100.0) < 0, "moment sign, F > 0");
    KB_CHECK(kb_geometry_moment(&g, 0.5, -100.0) > 0, "moment sign, F < 0");
    KB_CHECK_CLOSE(kb_geometry_moment(&g, 0.5, 100.0), -100.0 * kb_geometry_dx_dtheta(&g, 0.5), 1e-12,
                   "M = -F dx/dtheta");

    kb_geometry bad = {0.2, 0.1};
    KB_CHECK(kb_geometry_check(&bad) == KB_ERANGE, "ac >= ab refused");
    KB_CHECK(kb_strerror(KB_ERANGE)[0] == 'g', "message names geometry: %s", kb_strerror(KB_ERANGE));
    kb_geometry neg = {-0.01, 0.1};
    KB_CHECK(kb_geometry_check(&neg) == KB_ERANGE, "negative length refused");
    return kb_test_done("test_geometry");
}
