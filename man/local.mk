# man/: one page per program, plus kneebench-file(5) and kneebench-registers(7).
