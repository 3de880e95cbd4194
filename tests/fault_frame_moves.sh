#!/bin/bash
# fault_frame_moves — moves that start from an implausible measurement (first approach, ramp to the safe position) and a frame that never reports AT_SAFE
# (the rows of group moves in tests/fault_frame.sh, which has the table and its legend).
exec bash "${KB_SRCDIR:-.}/tests/fault_frame.sh" moves
