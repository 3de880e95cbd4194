# identify: build fragment (included from Makefile.am)
