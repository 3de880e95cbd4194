# Live view of kneebenchd: embedded HTTP server, sample ring, and the web page
# compiled into the binary (acquisition/web/embed.sh), so the daemon finds its page
# without any install path. Linked into kneebenchd and tests/test_live.
KB_LIVE_WEB = index.html live.js live.css \
	vendor/uplot/uPlot.iife.min.js vendor/uplot/uPlot.min.css vendor/uplot/LICENSE
KB_LIVE_WEB_FILES = $(KB_LIVE_WEB:%=acquisition/web/%)
EXTRA_DIST += $(KB_LIVE_WEB_FILES) acquisition/web/embed.sh acquisition/web/vendor/uplot/VERSION

acquisition/live_assets.c: $(KB_LIVE_WEB_FILES:%=$(srcdir)/%) $(srcdir)/acquisition/web/embed.sh
	$(AM_V_GEN)$(MKDIR_P) acquisition && \
	  $(SHELL) $(srcdir)/acquisition/web/embed.sh $(srcdir)/acquisition/web $(KB_LIVE_WEB) >$@.tmp && \
	  mv $@.tmp $@
CLEANFILES += acquisition/live_assets.c

noinst_LIBRARIES += acquisition/libkblive.a
acquisition_libkblive_a_SOURCES = acquisition/live.c acquisition/live.h \
	acquisition/live_ring.c acquisition/live_ring.h acquisition/live_assets.h
nodist_acquisition_libkblive_a_SOURCES = acquisition/live_assets.c
acquisition_libkblive_a_CPPFLAGS = $(AM_CPPFLAGS) -I$(top_srcdir)/acquisition
# Programs that embed the live view link this before $(KB_PROG_LIBS).
KB_LIVE_LIBS = acquisition/libkblive.a

check_PROGRAMS += tests/test_live
tests_test_live_SOURCES = tests/test_live.c
tests_test_live_CPPFLAGS = $(AM_CPPFLAGS) -I$(top_srcdir)/acquisition
tests_test_live_LDADD = $(KB_LIVE_LIBS) $(KB_PROG_LIBS)
KB_TESTS += tests/test_live

# End to end: daemon + emulator + web clients + headless Chromium (tests/live_view.sh).
KB_TESTS += tests/live_view.sh
# Live tracking: /trend equals kneebench trend --every 1 (tests/live_trend.sh).
KB_TESTS += tests/live_trend.sh
KB_TESTS += tests/live_alarm.sh tests/live_pause.sh tests/live_alarm_rules.sh
EXTRA_DIST += tests/live_trend.sh tests/live_alarm.sh tests/live_pause.sh tests/live_alarm_rules.sh
# A pause in a plain campaign; a band rule that re-arms only once a cycle clears it.
KB_TESTS += tests/live_pause_plain.sh tests/live_alarm_rearm.sh
EXTRA_DIST += tests/live_pause_plain.sh tests/live_alarm_rearm.sh
EXTRA_DIST += tests/live_view.sh tests/live/package.json tests/live/package-lock.json \
	tests/live/page.mjs tests/live/clients.py

# Live view under many idle or slow connections; a non-loopback address (issue 16).
KB_TESTS += tests/live_limits.sh
EXTRA_DIST += tests/live_limits.sh

# `make bench`: the same real-time run with and without 300 connections on the live view.
KB_BENCH += bench/live_flood.sh
EXTRA_DIST += bench/live_flood.sh
