# profiles: build fragment (included from Makefile.am)
