#!/bin/bash
# fault_frame_measure — implausible measurements: NaN force or position, a position of 1e30 m, frame time backwards, stuck or NaN, an actuator that does not follow
# (the rows of group measure in tests/fault_frame.sh, which has the table and its legend).
exec bash "${KB_SRCDIR:-.}/tests/fault_frame.sh" measure
