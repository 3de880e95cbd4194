# Non-recursive build: each area owns one fragment, so the folders show the
# architecture and each fragment can grow without touching the others.
ACLOCAL_AMFLAGS = -I m4
AM_CPPFLAGS = -I$(top_srcdir)/src -I$(top_srcdir)/common -DKB_DATADIR='"$(pkgdatadir)"' \
	-DKB_SRCDIR='"$(abs_top_srcdir)"' -DKB_BUILDDIR='"$(abs_top_builddir)"'
AM_CFLAGS = -std=gnu11 -Wall -Wextra -Wno-unused-parameter -O2 -g $(SAN_CFLAGS) \
	$(MODBUS_CFLAGS) $(HDF5_CFLAGS) $(GSL_CFLAGS) $(LAPACKE_CFLAGS) $(LIBCONFIG_CFLAGS) \
	$(JANSSON_CFLAGS) $(PLPLOT_CFLAGS) $(MHD_CFLAGS) $(NETTLE_CFLAGS)
AM_LDFLAGS = $(SAN_LDFLAGS)

bin_PROGRAMS =
noinst_LIBRARIES =
check_PROGRAMS =
dist_man_MANS =
EXTRA_DIST =
CLEANFILES =
dist_pkgdata_DATA =
# KB_TESTS: every test the runner executes (programs or scripts), in order.
KB_TESTS =
# KB_BENCH: every benchmark script `make bench` runs.
KB_BENCH =

# The library and the programs' support code link these.
KB_LIBS = src/libkneebench.a $(MODBUS_LIBS) $(HDF5_LIBS) -lhdf5_hl $(GSL_LIBS) $(LAPACKE_LIBS) \
	-llapack -lblas $(LIBCONFIG_LIBS) $(JANSSON_LIBS) $(NETTLE_LIBS) -lm -lpthread
KB_PROG_LIBS = common/libkbprog.a $(KB_LIBS) $(PLPLOT_LIBS) $(MHD_LIBS)

include src/local.mk
include common/local.mk
include profiles/local.mk
include acquisition/local.mk
include identify/local.mk
include man/local.mk
include tests/local.mk
include bench/local.mk
include fuzz/local.mk

EXTRA_DIST += quickstart debian-packages README.md HACKING.md .clang-format docs

# Our own runner instead of Automake's harness: it ends with the plain line
# "N passed, N failed" that CI reads, and prints where each failing test's log is.
check-local: $(check_PROGRAMS) $(bin_PROGRAMS)
	@KB_SRCDIR="$(abs_top_srcdir)" KB_BUILDDIR="$(abs_top_builddir)" \
	  $(SHELL) $(top_srcdir)/tests/run-tests $(KB_TESTS)

bench: all $(check_PROGRAMS)
	@KB_SRCDIR="$(abs_top_srcdir)" KB_BUILDDIR="$(abs_top_builddir)" \
	  $(SHELL) $(top_srcdir)/bench/run-bench $(KB_BENCH)
.PHONY: bench
