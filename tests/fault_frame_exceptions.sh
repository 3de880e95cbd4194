#!/bin/bash
# fault_frame_exceptions — Modbus exceptions: transient ones (busy, gateway) shorter and longer than give_up_s, codes the specification does not define
# (the rows of group exceptions in tests/fault_frame.sh, which has the table and its legend).
exec bash "${KB_SRCDIR:-.}/tests/fault_frame.sh" exceptions
