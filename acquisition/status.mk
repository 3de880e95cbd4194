# acquisition/status.mk: the status socket and run directory of kneebenchd, shared with
# kneebench status (kb_dstatus.c), and their tests (issue 16). Included from live.mk so
# that it needs no change to the other fragments; the lead may move the include to
# acquisition/local.mk.

# kneebench status checks the run directory with kb_dstatus.c's kb_ds_check_run_dir.
kneebench_status_SOURCES += acquisition/kb_dstatus.c
kneebench_status_CFLAGS = $(AM_CFLAGS) $(SYSTEMD_CFLAGS)
kneebench_status_LDADD += $(SYSTEMD_LIBS)

# The protocol's pieces (request parsing, who may talk) and the run-directory checks.
check_PROGRAMS += tests/test_dstatus
tests_test_dstatus_SOURCES = tests/test_dstatus.c acquisition/kb_dstatus.c
tests_test_dstatus_CPPFLAGS = $(AM_CPPFLAGS) -I$(top_srcdir)/acquisition
tests_test_dstatus_CFLAGS = $(AM_CFLAGS) $(SYSTEMD_CFLAGS)
tests_test_dstatus_LDADD = $(KB_PROG_LIBS) $(SYSTEMD_LIBS)
KB_TESTS += tests/test_dstatus

# End to end through the daemon: socket mode under umask 000, another uid, malformed
# requests, slow clients, run directory and log file not ours.
KB_TESTS += tests/status_socket.sh
EXTRA_DIST += tests/status_socket.sh tests/status_clients.py
