#!/bin/bash
# fault_frame_stream — a garbled stream: a wrong byte count, a resent stale reply, a link that drops again after each reconnect
# (the rows of group stream in tests/fault_frame.sh, which has the table and its legend).
exec bash "${KB_SRCDIR:-.}/tests/fault_frame.sh" stream
