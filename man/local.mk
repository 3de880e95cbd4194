# man/: one page per program, plus kneebench-file(5) and kneebench-registers(7). Each
# page is declared (dist_man_MANS) in the fragment that builds what it documents.
