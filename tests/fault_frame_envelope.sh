#!/bin/bash
# fault_frame_envelope — issue 20's faults: a glitched, reset or frozen reading, a reboot, a
# setup reset, late answers (the rows of group envelope in tests/fault_frame.sh, which has
# the table and its legend); every row also counts, from the frame's side, the commands
# outside the command envelope (none allowed).
exec bash "${KB_SRCDIR:-.}/tests/fault_frame.sh" envelope
