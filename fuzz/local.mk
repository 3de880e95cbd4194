# fuzz/: libFuzzer harnesses (one per untrusted-input parser), their kept corpora and
# every crash ever found. `make check` replays corpus + regressions through the plain
# driver fuzz/replay.c (gcc only); `make fuzz` (fuzz/run-fuzz, clang) fuzzes for real.
# Add a harness NAME: fuzz/fuzz_NAME.c, fuzz/corpus/NAME/ (seeds), and the four lines
# below for it (replay program, its name, its libraries, and the test).
EXTRA_DIST += fuzz/kb_fuzz.h fuzz/replay.c fuzz/run-fuzz fuzz/mkseed_h5.c fuzz/corpus fuzz/regressions \
	tests/sanitizers/lsan.supp

check_PROGRAMS += fuzz/replay_h5file
fuzz_replay_h5file_SOURCES = fuzz/fuzz_h5file.c fuzz/replay.c fuzz/kb_fuzz.h
fuzz_replay_h5file_CPPFLAGS = $(AM_CPPFLAGS) -DKB_FUZZ_NAME='"h5file"'
fuzz_replay_h5file_LDADD = $(KB_LIBS)
KB_TESTS += fuzz/replay_h5file

fuzz: all
	@KB_SRCDIR="$(abs_top_srcdir)" KB_BUILDDIR="$(abs_top_builddir)" \
	  $(SHELL) $(top_srcdir)/fuzz/run-fuzz $(KB_FUZZ)
.PHONY: fuzz
