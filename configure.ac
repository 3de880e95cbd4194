AC_PREREQ([2.69])
AC_INIT([kneebench], [0.1.0], [], [kneebench])
AC_CONFIG_SRCDIR([src/kb_error.c])
AC_CONFIG_AUX_DIR([build-aux])
AC_CONFIG_MACRO_DIR([m4])
AM_INIT_AUTOMAKE([foreign subdir-objects -Wall -Wno-portability silent-rules])
AM_SILENT_RULES([yes])
AC_PROG_CC
AM_PROG_AR
AC_PROG_RANLIB
PKG_PROG_PKG_CONFIG

# Each dependency names the Debian package that provides it, so a user on a fresh
# Debian 12 machine knows exactly what to install when configure stops.
m4_define([KB_REQUIRE], [
  PKG_CHECK_MODULES([$1], [$2], [],
    [AC_MSG_ERROR([$2 not found: install the Debian package $3 (apt-get install $3)])])
])
KB_REQUIRE([MODBUS], [libmodbus >= 3.1], [libmodbus-dev])
KB_REQUIRE([HDF5], [hdf5 >= 1.10], [libhdf5-dev])
KB_REQUIRE([GSL], [gsl >= 2.5], [libgsl-dev])
KB_REQUIRE([LAPACKE], [lapacke >= 3.8], [liblapacke-dev])
KB_REQUIRE([LIBCONFIG], [libconfig >= 1.5], [libconfig-dev])
KB_REQUIRE([JANSSON], [jansson >= 2.12], [libjansson-dev])
KB_REQUIRE([PLPLOT], [plplot >= 5.13], [libplplot-dev plplot-driver-cairo])
KB_REQUIRE([MHD], [libmicrohttpd >= 0.9.70], [libmicrohttpd-dev])
KB_REQUIRE([SYSTEMD], [libsystemd >= 247], [libsystemd-dev])
# SHA-256 for provenance (kb_prov.h): nettle is already in the process through GnuTLS
# (libmicrohttpd), and nettle-dev comes with libmicrohttpd-dev.
KB_REQUIRE([NETTLE], [nettle >= 3.4], [nettle-dev])

# The commit the build comes from, recorded in the provenance of derived results. Taken
# at configure time ("-dirty" when the tree had uncommitted changes then).
KB_GIT_COMMIT=`cd "$srcdir" && git rev-parse --short=12 HEAD 2>/dev/null`
AS_IF([test -n "$KB_GIT_COMMIT"],
  [(cd "$srcdir" && git diff --quiet HEAD 2>/dev/null) || KB_GIT_COMMIT="$KB_GIT_COMMIT-dirty"],
  [KB_GIT_COMMIT=unknown])
AC_DEFINE_UNQUOTED([KB_GIT_COMMIT], ["$KB_GIT_COMMIT"], [git commit at configure time])

AC_ARG_ENABLE([sanitizers],
  [AS_HELP_STRING([--enable-sanitizers], [build with AddressSanitizer and UndefinedBehaviorSanitizer])],
  [kb_san=$enableval], [kb_san=no])
AS_IF([test "x$kb_san" = xyes], [
  SAN_CFLAGS="-fsanitize=address,undefined -fno-omit-frame-pointer -fno-sanitize-recover=undefined"
  SAN_LDFLAGS="-fsanitize=address,undefined"
])
AC_SUBST([SAN_CFLAGS])
AC_SUBST([SAN_LDFLAGS])

AC_CHECK_LIB([m], [cos])
AC_CHECK_LIB([pthread], [pthread_create])

AC_CONFIG_FILES([Makefile])
AC_OUTPUT
