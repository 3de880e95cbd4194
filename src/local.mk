# src/: the kneebench library. One public header per subsystem, prefix kb_.
noinst_LIBRARIES += src/libkneebench.a
src_libkneebench_a_SOURCES = \
	src/kb_error.c src/kb_error.h \
	src/kb_geometry.c src/kb_geometry.h
src_libkneebench_a_SOURCES += src/kb_model.c src/kb_model.h
src_libkneebench_a_SOURCES += src/kb_plan.c src/kb_plan.h

src_libkneebench_a_SOURCES += src/kb_regmap.c src/kb_regmap.h

src_libkneebench_a_SOURCES += src/kb_h5.c src/kb_h5.h src/kb_file.c src/kb_file.h
dist_man_MANS += man/kneebench-file.5
src_libkneebench_a_SOURCES += src/kb_regress.c src/kb_regress.h
src_libkneebench_a_SOURCES += src/kb_signal.c src/kb_signal.h
src_libkneebench_a_SOURCES += src/kb_record.c src/kb_record.h
src_libkneebench_a_SOURCES += src/kb_config.c src/kb_config.h
src_libkneebench_a_SOURCES += src/kb_world.c src/kb_world.h
src_libkneebench_a_SOURCES += src/kb_profile.c src/kb_profile.h
src_libkneebench_a_SOURCES += src/kb_identify.c src/kb_identify.h
src_libkneebench_a_SOURCES += src/kb_export.c src/kb_export.h
# specimen/test metadata (format version 2) and provenance of derived results
src_libkneebench_a_SOURCES += src/kb_meta.c src/kb_meta.h
src_libkneebench_a_SOURCES += src/kb_prov.c src/kb_prov.h
src_libkneebench_a_SOURCES += src/kb_effects.c src/kb_effects.h
# diagnose: the engine in parts (src/diagnose/internal.h says which does what)
src_libkneebench_a_SOURCES += src/kb_diagnose.h src/diagnose/internal.h \
	src/diagnose/effects.c src/diagnose/fit.c src/diagnose/search.c \
	src/diagnose/bootstrap.c src/diagnose/candidate.c src/diagnose/invariance.c src/diagnose/select.c \
	src/diagnose/setup.c src/diagnose/where.c src/diagnose/report.c \
	src/diagnose/save.c src/diagnose/folds.c src/diagnose/diagnose.c
