# acquisition/daemon.mk: the acquisition daemon kneebenchd, kneebench recover, status and
# demo, their tests and man pages (the frame emulator has its own fragment).
check_PROGRAMS += tests/test_record
tests_test_record_SOURCES = tests/test_record.c
tests_test_record_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_record

check_PROGRAMS += tests/test_config
tests_test_config_SOURCES = tests/test_config.c
tests_test_config_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_config
EXTRA_DIST += acquisition/kneebenchd.conf.example
