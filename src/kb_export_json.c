/* kb_export_json.c — the sidecar NAME.json written with every target but c-complex:
 * the model's parameters, ranges, ports and provenance in a form a program can read,
 * the same facts the generated comments give a reader. */
#include <jansson.h>
#include <math.h>
#include <stdlib.h>

#include "kb_export_graph.h"

static json_t *kb_range(double lo, double hi) { return json_pack("[f, f]", lo, hi); }

static json_t *kb_ports_json(const kb_port *p, int n)
{
    json_t *a = json_array();
    for (int i = 0; i < n; i++)
        json_array_append_new(
            a, json_pack("{s:s, s:s, s:s}", "name", p[i].sym, "units", p[i].units, "meaning", p[i].what));
    return a;
}

/* One exported effect, named as in the file (kb_effect_name): its parameters (SI) and
 * how it enters the exported model. */
static void kb_fx_json(json_t *a, kb_effect e, const char *form, json_t *params)
{
    json_array_append_new(
        a, json_pack("{s:s, s:s, s:o}", "effect", kb_effect_name(e), "form", form, "parameters", params));
}

/* An effect's parameters in the sidecar: key unit-suffixed (json), per phase an object
 * by phase. */
static json_t *kb_fx_params_json(const kb_export_spec *s, kb_effect e, const kb_ext_fx *x)
{
    json_t *o = json_object();
    for (int k = 0; k < kb_ext_nparams(x); k++) {
        const kb_ext_param *p = &x->param[k];
        const double *v = s->fx.v[e][k];
        if (!p->per_phase) {
            json_object_set_new(o, p->json ? p->json : p->name, json_real(v[0]));
            continue;
        }
        for (int ph = 0; ph < kb_model_nphases(s->kind); ph++)
            json_object_set_new(o, kb_model_phase_name(s->kind, ph), json_real(v[ph]));
    }
    return o;
}

static json_t *kb_extended_json(const kb_export_spec *s)
{
    json_t *a = json_array();
    const kb_ext_fx *x;
    for (int i = 0, e; (e = kbx_listed(s, i, &x)) >= 0; i++)
        kb_fx_json(a, (kb_effect)e, x->form ? x->form : "", kb_fx_params_json(s, (kb_effect)e, x));
    return json_pack("{s:s, s:o, s:s, s:s}", "diagnosis", s->model_group, "effects", a, "left_out", s->left_out,
                     "abs_and_sign",
                     s->smooth == 1 ? "exact |xd| (as diagnose)" : "|xd| ~ xd tanh(xd/v0), v0 as exported");
}

static json_t *kb_switch_json(const kb_switch_params *sw)
{
    return json_pack("{s:f, s:f, s:f, s:f, s:f, s:f}", "v0_m_per_s", sw->v0, "x0_m", sw->x0, "x_hy_m", sw->x_hy,
                     "x_r_m", sw->x_hy + 4.0 * sw->x0, "k_set_per_s", sw->k_set, "k_reset_per_s", sw->k_reset);
}

static char *kb_sidecar(kb_render *r)
{
    const kb_export_spec *s = r->s;
    kb_switch_params sw = kb_export_switch(s);
    json_t *o = json_object(), *coef = json_object(), *phases = json_array(), *rows = json_array();
    double sg = s->angle_sign, q1 = (s->theta_min - s->angle_offset) * sg, q2 = (s->theta_max - s->angle_offset) * sg;
    for (int p = 0; p < kb_model_nphases(s->kind); p++) {
        json_array_append_new(phases, json_string(kb_model_phase_name(s->kind, p)));
        json_object_set_new(coef, kb_model_phase_name(s->kind, p),
                            json_pack("{s:f, s:f, s:f}", "c_Ns_per_m", s->coef[3 * p], "k_N_per_m", s->coef[3 * p + 1],
                                      "f_N", s->coef[3 * p + 2]));
    }
    for (size_t i = 0; i < s->nsmooth; i++) {
        const kb_export_smooth_row *w = &s->smooth_rows[i];
        json_array_append_new(rows, json_pack("{s:s, s:I, s:f, s:f, s:f, s:f, s:f, s:f, s:f}", "run", w->run, "n",
                                              (json_int_t)w->n, "rms_dM_Nm", w->rms_dM, "max_dM_Nm", w->max_dM,
                                              "rms_M_Nm", w->rms_M, "rms_dF_N", w->rms_dF, "max_dF_N", w->max_dF,
                                              "rmse_measured_as_saved_N", w->rmse_fit, "rmse_measured_as_exported_N",
                                              w->rmse_export));
    }
    json_object_set_new(o, "format", json_string("kneebench-export"));
    json_object_set_new(o, "format_version", json_integer(1));
    json_object_set_new(o, "name", json_string(s->name));
    char src[128];
    kbx_source_text(s, src, sizeof src);
    json_object_set_new(o, "model", json_string(s->extended ? "extended" : kb_model_name(s->kind)));
    json_object_set_new(o, "base_model", json_string(kb_model_name(s->kind)));
    json_object_set_new(o, "model_group", json_string(src));
    json_object_set_new(o, "setting", json_string(s->setting));
    json_object_set_new(o, "phases", phases);
    json_object_set_new(o, "coefficients", coef);
    json_object_set_new(o, "switch", kb_switch_json(&sw));
    json_object_set_new(o, "switch_as_fitted", kb_switch_json(&s->sw_fit));
    json_object_set_new(o, "smoothing",
                        json_pack("{s:f, s:b, s:s, s:o}", "factor", s->smooth, "refitted", s->refit, "what",
                                  s->refit ? "v0 and x0 multiplied by factor; coefficients refitted on the fit runs"
                                           : "v0 and x0 multiplied by factor; coefficients as saved",
                                  "moment_change_on_campaign_data", rows));
    json_object_set_new(o, "latch",
                        s->latch_fixed ? json_pack("{s:b, s:f}", "state", 0, "fixed_value", s->latch_value)
                                       : json_pack("{s:b, s:s}", "state", 1, "initial", "0 at run start"));
    json_object_set_new(o, "geometry",
                        json_pack("{s:f, s:f, s:f}", "ac_m", s->geom.ac, "ab_m", s->geom.ab, "bc0_m",
                                  kb_geometry_bc(&s->geom, M_PI_2)));
    json_object_set_new(o, "angle_map",
                        json_pack("{s:s, s:f, s:f, s:f}", "convention",
                                  "knee flexion theta = sign * q + offset; moment on q = sign * M", "sign",
                                  s->angle_sign, "offset_rad", s->angle_offset, "offset_deg",
                                  s->angle_offset * 180 / M_PI));
    json_object_set_new(
        o, "valid_range",
        json_pack("{s:o, s:o, s:o, s:o, s:o, s:o, s:s}", "knee_flexion_deg",
                  kb_range(s->theta_min * 180 / M_PI, s->theta_max * 180 / M_PI), "knee_rate_deg_per_s",
                  kb_range(s->rate_min * 180 / M_PI, s->rate_max * 180 / M_PI), "q_rad",
                  kb_range(fmin(q1, q2), fmax(q1, q2)), "qd_rad_per_s",
                  kb_range(fmin(sg * s->rate_min, sg * s->rate_max), fmax(sg * s->rate_min, sg * s->rate_max)),
                  "piston_position_m", kb_range(s->x_min, s->x_max), "piston_velocity_m_per_s",
                  kb_range(s->v_min, s->v_max), "from", "every sample of the runs listed in source.runs"));
    json_object_set_new(o, "inputs", kb_ports_json(r->in_q, r->nin));
    json_object_set_new(o, "outputs", kb_ports_json(r->out_q, r->nout));
    json_object_set_new(o, "piston_inputs", kb_ports_json(r->in_p, r->nin));
    json_object_set_new(o, "piston_outputs", kb_ports_json(r->out_p, r->nout));
    json_object_set_new(o, "states", kb_ports_json(r->in_q + 3, r->m.nstate));
    if (s->extended)
        json_object_set_new(o, "extended", kb_extended_json(s));
    json_object_set_new(
        o, "source",
        json_pack("{s:s, s:s, s:s, s:s, s:s}", "file", s->source, "runs", s->runs, "fit_runs", s->fit_runs,
                  "run_data_sha256", s->sha256, "hash_recipe",
                  "sha256 over the runs in source.runs, in that order, as for provenance_data_sha256 "
                  "(kneebench-file(5), PROVENANCE): for each, its id and a NUL byte, the sample count as "
                  "uint64 LE, then time, position_cmd, position, force as float64 LE, cycle as int32 LE, "
                  "flags as uint16 LE"));
    json_object_set_new(o, "toolkit", json_sprintf("kneebench %s", s->version));
    json_object_set_new(o, "toolkit_commit", json_string(s->commit));
    if (s->model_saved)
        json_object_set_new(o, "model_provenance",
                            json_pack("{s:s, s:s, s:s, s:s, s:b}", "created", s->model_created, "git_commit",
                                      s->model_commit, "command_line", s->model_command, "velocity_method",
                                      s->model_velocity, "data_still_matches", s->model_data_matches));
    char *text = json_dumps(o, JSON_INDENT(2) | JSON_REAL_PRECISION(17));
    json_decref(o);
    return text;
}

/* The sidecar as a file like the others: the JSON text and a newline. */
void kbx_render_json(sbuf *b, kb_render *r)
{
    char *js = kb_sidecar(r);
    if (js)
        kbx_printf(b, "%s\n", js);
    else
        b->oom = 1;
    free(js);
}
