# common/: support code shared by the programs (logging, command line, exit codes,
# plots) and the front program `kneebench COMMAND`, which runs kneebench-COMMAND.
# The library in src/ never uses it: only programs print.
noinst_LIBRARIES += common/libkbprog.a
common_libkbprog_a_SOURCES = \
	common/kb_log.c common/kb_log.h \
	common/kb_cli.c common/kb_cli.h \
	common/kb_plot.c common/kb_plot.h

bin_PROGRAMS += kneebench
kneebench_SOURCES = common/kneebench.c
kneebench_CPPFLAGS = $(AM_CPPFLAGS) -DKB_LIBEXECDIR='"$(bindir)"'
kneebench_LDADD = $(KB_PROG_LIBS)
dist_man_MANS += man/kneebench.1
