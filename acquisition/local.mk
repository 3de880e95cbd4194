# acquisition: build fragment (included from Makefile.am)
include acquisition/daemon.mk
include acquisition/frame.mk
include acquisition/live.mk
