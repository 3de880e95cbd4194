/* kb_link.h — the daemon's Modbus TCP link to the load frame (kneebench-registers(7)):
 * one FC 0x17 write-and-read exchange per sample, the info block, dial settings.
 *
 * Status: KB_ELINK when the connection failed or dropped, an answer was garbled (the
 * stream is not trusted: the message names what differs), or the frame answered a
 * transient Modbus exception (5, 6, 0x0A, 0x0B): reconnect and flag a gap, within
 * reconnect.give_up_s. KB_EINVAL when the first requests after kb_link_open meet
 * exception 1, 2 or 3 (the map is not at the configured register base or unit: a
 * configuration error). KB_EFRAME when the frame answered wrongly otherwise: any other
 * exception (named as in the Modbus specification), an answer to another command's
 * seq. KB_EFORMAT when the info block is not a kneebench map. An answer with an
 * earlier transaction id (resent, or late) is skipped, not an error. */
#ifndef KB_LINK_H
#define KB_LINK_H

#include "kb_regmap.h"

typedef struct kb_link kb_link;

/* Create and connect. host: name or address. base: added to every register address. */
int kb_link_open(const char *host, int port, int unit_id, double timeout_s, int base,
                 kb_link **out);
/* Drop the connection and connect again (once; the caller owns the backoff). */
int kb_link_reconnect(kb_link *l);
void kb_link_free(kb_link *l);

int kb_link_read_info(kb_link *l, kb_frame_info *info);
/* One sample: write the command block, read the measurement block. The frame must echo
 * the command's seq (else KB_EFRAME: the frame applied another command). */
int kb_link_exchange(kb_link *l, const kb_frame_cmd *cmd, kb_frame_meas *meas);
/* The same exchange in two halves: send the command, and later read its answer. One
 * command at a time (KB_EINVAL otherwise): the frame never sees two outstanding. The
 * daemon sleeps to the next deadline in between, so that at the frame rate it wakes once per
 * sample rather than twice (the answer is waiting when it wakes). A link failure in
 * either half drops the connection (KB_ELINK). */
int kb_link_send(kb_link *l, const kb_frame_cmd *cmd);
int kb_link_receive(kb_link *l, kb_frame_meas *meas);
/* Read the info block (the frame's setup) within every n-th exchange (0: never, the
 * default): one FC 0x17 read of registers 16-81 instead of 16-37, so the setup is
 * verified without an extra request. From the next kb_link_send on. */
void kb_link_set_setup_every(kb_link *l, unsigned n);
/* The setup that came with the last answer: 1 (*info filled), 0 when that exchange did
 * not read it, -1 when the info block read is not a kneebench map (magic or version
 * changed: *info holds what was read). */
int kb_link_setup(const kb_link *l, kb_frame_info *info);
/* Emulator only: the dial registers. */
int kb_link_set_dials(kb_link *l, int flexion, int extension);
int kb_link_set_safe_position(kb_link *l, double x);

#endif
