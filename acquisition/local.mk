# acquisition: build fragment (included from Makefile.am)
