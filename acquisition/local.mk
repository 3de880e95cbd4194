# acquisition/: the daemon kneebenchd and its tools, the load-frame emulator, the live
# view, the status socket; one fragment each.
include acquisition/daemon.mk
include acquisition/frame.mk
include acquisition/live.mk
include acquisition/status.mk
