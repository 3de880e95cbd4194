# common/: support code shared by the programs (logging, command line, exit codes).
# The library in src/ never uses it: only programs print.
noinst_LIBRARIES += common/libkbprog.a
common_libkbprog_a_SOURCES = \
	common/kb_log.c common/kb_log.h \
	common/kb_cli.c common/kb_cli.h

bin_PROGRAMS += kneebench
kneebench_SOURCES = common/kneebench.c
kneebench_CPPFLAGS = $(AM_CPPFLAGS) -DKB_LIBEXECDIR='"$(bindir)"'
kneebench_LDADD = $(KB_PROG_LIBS)
common_libkbprog_a_SOURCES += common/kb_plot.c common/kb_plot.h
