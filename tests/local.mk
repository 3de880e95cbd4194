# tests/: one unit test program per library module, and end-to-end program tests.
# Add a unit test:  check_PROGRAMS += tests/test_X ; KB_TESTS += tests/test_X
# Add a script test: KB_TESTS += tests/NAME.sh (or .py), run from the build tree.
EXTRA_DIST += tests/run-tests tests/kb_test.h tests/fresh-machine.sh
TEST_LDADD = $(KB_LIBS)

check_PROGRAMS += tests/test_geometry
tests_test_geometry_SOURCES = tests/test_geometry.c
tests_test_geometry_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_geometry

check_PROGRAMS += tests/test_model
tests_test_model_SOURCES = tests/test_model.c
tests_test_model_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_model

check_PROGRAMS += tests/test_plan
tests_test_plan_SOURCES = tests/test_plan.c
tests_test_plan_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_plan

check_PROGRAMS += tests/test_regmap
tests_test_regmap_SOURCES = tests/test_regmap.c
tests_test_regmap_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_regmap

check_PROGRAMS += tests/test_iomap
tests_test_iomap_SOURCES = tests/test_iomap.c
tests_test_iomap_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_iomap

check_PROGRAMS += tests/test_plot
tests_test_plot_SOURCES = tests/test_plot.c
tests_test_plot_LDADD = $(KB_PROG_LIBS)
KB_TESTS += tests/test_plot

check_PROGRAMS += tests/test_record
tests_test_record_SOURCES = tests/test_record.c
tests_test_record_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_record

check_PROGRAMS += tests/test_config
tests_test_config_SOURCES = tests/test_config.c
tests_test_config_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_config

check_PROGRAMS += tests/test_file
tests_test_file_SOURCES = tests/test_file.c
tests_test_file_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_file tests/file_interop.sh
EXTRA_DIST += tests/file_interop.sh
check_PROGRAMS += tests/test_names
tests_test_names_SOURCES = tests/test_names.c
tests_test_names_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_names

check_PROGRAMS += tests/test_regress
tests_test_regress_SOURCES = tests/test_regress.c
tests_test_regress_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_regress

check_PROGRAMS += tests/test_signal
tests_test_signal_SOURCES = tests/test_signal.c
tests_test_signal_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_signal
check_PROGRAMS += tests/test_profile
tests_test_profile_SOURCES = tests/test_profile.c
tests_test_profile_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_profile

check_PROGRAMS += tests/test_world
tests_test_world_SOURCES = tests/test_world.c
tests_test_world_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_world

# kneebench-frame end to end (mbpoll, FC 0x17 replay against --generate, SIGTERM)
check_PROGRAMS += tests/frame_replay
tests_frame_replay_SOURCES = tests/frame_replay.c
tests_frame_replay_LDADD = $(TEST_LDADD)
KB_TESTS += tests/frame_e2e.sh
EXTRA_DIST += tests/frame_e2e.sh

# kneebench frame --io-map: the emulated coupler over TCP (FC 0x17 on and off) and RTU
check_PROGRAMS += tests/iomap_client
tests_iomap_client_SOURCES = tests/iomap_client.c
tests_iomap_client_LDADD = $(TEST_LDADD)
KB_TESTS += tests/frame_iomap.sh tests/iomap_quantisation.sh
EXTRA_DIST += tests/frame_iomap.sh tests/iomap_quantisation.sh
KB_TESTS += tests/frame_default_world.sh
EXTRA_DIST += tests/frame_default_world.sh
# a real-time campaign through the daemon drifts on the clock diagnose reads (issue 21, item 4)
KB_TESTS += tests/frame_bench_drift.sh
EXTRA_DIST += tests/frame_bench_drift.sh

check_PROGRAMS += tests/test_identify
tests_test_identify_SOURCES = tests/test_identify.c
tests_test_identify_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_identify
# ---- diagnose ----
check_PROGRAMS += tests/kb-plan-subset
tests_kb_plan_subset_SOURCES = tests/kb-plan-subset.c
tests_kb_plan_subset_LDADD = $(TEST_LDADD)
KB_TESTS += tests/diagnose_hidden.py
EXTRA_DIST += tests/diagnose_hidden.py tests/diag_synth.h
check_PROGRAMS += tests/test_diagnose
tests_test_diagnose_SOURCES = tests/test_diagnose.c tests/diag_synth.h
tests_test_diagnose_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_diagnose
check_PROGRAMS += tests/test_diag_checks
tests_test_diag_checks_SOURCES = tests/test_diag_checks.c
tests_test_diag_checks_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_diag_checks
check_PROGRAMS += tests/test_diag_loro
tests_test_diag_loro_SOURCES = tests/test_diag_loro.c
tests_test_diag_loro_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_diag_loro
KB_TESTS += tests/diagnose_emps.py
EXTRA_DIST += tests/diagnose_emps.py
KB_TESTS += tests/diagnose_mr.py
KB_TESTS += tests/diagnose_pneumatic.py tests/diagnose_checks_real.py
EXTRA_DIST += tests/diagnose_pneumatic.py tests/diagnose_checks_real.py
EXTRA_DIST += tests/diagnose_mr.py tests/diagnose_coverage.py
KB_TESTS += tests/diagnose_coverage_quick.sh
KB_TESTS += tests/diagnose_stribeck_quick.sh
KB_TESTS += tests/diagnose_drift.py tests/diagnose_vocabulary.py tests/diagnose_rivals.py
EXTRA_DIST += tests/diagnose_drift.py tests/diagnose_vocabulary.py tests/diagnose_rivals.py tests/kb_vocab.py
EXTRA_DIST += tests/diagnose_coverage_quick.sh tests/diagnose_stribeck_quick.sh
KB_TESTS += tests/diagnose_final_checks.py
EXTRA_DIST += tests/diagnose_final_checks.py

# ---- fault tests: the fault matrix of docs/RELIABILITY.md ----
# libenospc.so: LD_PRELOAD shim that fills the disk on demand (tests/enospc_preload.c).
check_PROGRAMS += tests/libenospc.so
tests_libenospc_so_SOURCES = tests/enospc_preload.c
tests_libenospc_so_CFLAGS = $(AM_CFLAGS) -fPIC
tests_libenospc_so_LDFLAGS = -shared
tests_libenospc_so_LDADD = -ldl
KB_TESTS += tests/fault_disk_full.sh
EXTRA_DIST += tests/fault_disk_full.sh
KB_TESTS += tests/fault_link_drop.sh
EXTRA_DIST += tests/fault_link_drop.sh tests/tcp_drop_proxy.py
KB_TESTS += tests/fault_bad_inputs.sh
EXTRA_DIST += tests/fault_bad_inputs.sh
KB_TESTS += tests/diagnose_cli.sh
EXTRA_DIST += tests/diagnose_cli.sh
# ---- kneebenchd refuses to overwrite an existing campaign file ----
KB_TESTS += tests/daemon_overwrite.sh
EXTRA_DIST += tests/daemon_overwrite.sh
# ---- kb_record's compaction at run end when the disk is full for its copy ----
KB_TESTS += tests/record_compact_full.sh
EXTRA_DIST += tests/record_compact_full.sh
# ---- one writer per campaign file, readers harmless (issue 20, item 6) ----
KB_TESTS += tests/record_foreign_writers.sh tests/record_readers.sh
EXTRA_DIST += tests/record_foreign_writers.sh tests/record_readers.sh tests/hold_proxy.py \
              tests/same_campaign.py
# ---- a frame that misbehaves on cue (issue 16): tests/hostile_frame.py, one row per fault ----
KB_TESTS += tests/fault_frame_measure.sh tests/fault_frame_moves.sh \
            tests/fault_frame_exceptions.sh tests/fault_frame_stream.sh tests/fault_frame_envelope.sh \
            tests/fault_frame_iomap.sh
EXTRA_DIST += tests/fault_frame.sh tests/hostile_frame.py tests/fault_frame_measure.sh \
              tests/fault_frame_moves.sh tests/fault_frame_exceptions.sh tests/fault_frame_stream.sh \
              tests/fault_frame_envelope.sh tests/fault_frame_iomap.sh
# the property test of issue 20: seeded random fault schedules (1000 in make soak)
KB_TESTS += tests/fault_fuzz.sh tests/fault_fuzz_iomap.sh
EXTRA_DIST += tests/fault_fuzz.sh tests/fault_fuzz_iomap.sh
# the bad-command counts of both test frames, and daemon_lib.sh failing a test on them
KB_TESTS += tests/frame_counts.sh
EXTRA_DIST += tests/frame_counts.sh
# the emulator's envelope counts per client connection (a hand-over charged to its writer)
KB_TESTS += tests/frame_client_envelope.sh
EXTRA_DIST += tests/frame_client_envelope.sh
# ---- export (kneebench-export(1)): generated code checked against kneebench ----
# export_harness.c is compiled by the scripts with the generated code, at test time.
KB_TESTS += tests/export_c.sh
EXTRA_DIST += tests/export_c.sh tests/export_lib.sh tests/export_harness.c
# Sourced by the import, info and compare tests (identify/local.mk lists them).
EXTRA_DIST += tests/seed_lib.sh tests/import_lib.sh tests/trend_lib.sh
KB_TESTS += tests/export_mex.sh tests/export_mujoco.sh tests/export_opensim.py tests/export_cli.py tests/export_swing.sh
KB_TESTS += tests/export_extended.sh tests/export_checks.py
EXTRA_DIST += tests/export_extended.sh tests/export_checks.py
EXTRA_DIST += tests/export_mex.sh tests/export_mujoco.sh tests/export_mujoco_check.c tests/export_opensim.py tests/export_cli.py tests/export_swing.sh
check_PROGRAMS += tests/test_export
tests_test_export_SOURCES = tests/test_export.c
tests_test_export_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_export
check_PROGRAMS += tests/test_extended
tests_test_extended_SOURCES = tests/test_extended.c tests/diag_synth.h
tests_test_extended_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_extended

# every effect of the list has every part of the recipe (HACKING.md), by name
check_PROGRAMS += tests/test_effect_recipe
tests_test_effect_recipe_SOURCES = tests/test_effect_recipe.c tests/diag_synth.h
tests_test_effect_recipe_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_effect_recipe
# Programs as outlines: main <= 60 lines, other functions <= 100 (issue 22, item 5).
KB_TESTS += tests/code_shape.sh
EXTRA_DIST += tests/code_shape.sh
# one long run of a plan (trend tests and bench)
check_PROGRAMS += tests/kb-plan-long
tests_kb_plan_long_SOURCES = tests/kb-plan-long.c
tests_kb_plan_long_LDADD = $(KB_LIBS)
check_PROGRAMS += tests/test_trend
tests_test_trend_SOURCES = tests/test_trend.c
tests_test_trend_LDADD = $(TEST_LDADD)


# Durability plans (issue 23)
check_PROGRAMS += tests/test_plan_durability
tests_test_plan_durability_SOURCES = tests/test_plan_durability.c
tests_test_plan_durability_LDADD = $(TEST_LDADD)
KB_TESTS += tests/test_plan_durability
