/* kb_claim.h — one writer per campaign file (kneebench-file(5), ONE WRITER).
 *
 * Every program that writes a campaign file claims it first: kneebenchd and any other
 * recorder (kb_record.h) for the whole campaign, and the programs that write a file
 * whole or add to it (import, identify --save, diagnose --save, recover: kb_file.h,
 * kb_record_recover) for as long as they have it open. A claim is an exclusive lock on
 * PATH.lock, a file next to the campaign file that the compaction's rename never
 * replaces, holding the holder's pid, program and kind. A second writer is refused,
 * its message naming the holder ("FILE is being recorded by kneebenchd, pid N"), before
 * it touches the file. Readers ask who holds it without taking anything
 * (kb_claim_holder_of), so no reader, however often it asks, can keep a writer out.
 *
 * Why a lock file and not HDF5's own file lock: HDF5 1.10 (1.10.7 on) flock()s the
 * file it opens, shared for readers and exclusive for writers, and its writer's lock
 * fails at once (no waiting) when any reader has the file open. A recorder has to
 * close and reopen its file at every run boundary (SWMR forbids attribute changes),
 * so a reader in a loop, ours or an h5py script, made the reopen fail and stopped the
 * campaign. So recorders open with HDF5's lock off and rely on this claim, which
 * readers never take; and readers of a file being recorded read it with SWMR.
 *
 * The lock is an open file description lock (fcntl F_OFD_SETLK), for three reasons:
 * it belongs to the open file description, so it survives the fork that detaches the
 * daemon (a POSIX fcntl lock belongs to the process and would be lost, and dropped when
 * any descriptor of the file closes); the kernel releases it however the holder ends
 * (SIGKILL included: a lock file left behind is not held, and the next claim takes
 * it, so a dead holder never blocks anyone); and it can be tested without being taken
 * (F_OFD_GETLK), which flock() cannot: a reader probing with flock() would hold the
 * lock for an instant and could make a claim made at that instant fail.
 */
#ifndef KB_CLAIM_H
#define KB_CLAIM_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct kb_claim kb_claim;

/* What the holder does with the file, for its readers. */
enum kb_claim_kind {
    KB_CLAIM_UNKNOWN = 0, /* a lock file without it (written by an older kneebench) */
    KB_CLAIM_RECORD = 1,  /* recorded run by run: finished runs readable with SWMR */
    KB_CLAIM_WRITE = 2    /* written or changed whole: not readable until it ends */
};

typedef struct kb_claim_holder {
    long pid;      /* 0 when unknown */
    char prog[32]; /* "kneebenchd", "kneebench-import", ...; "" when unknown */
    int kind;      /* enum kb_claim_kind */
} kb_claim_holder;

/* Claim PATH (kind: KB_CLAIM_RECORD or KB_CLAIM_WRITE) without looking at the campaign
 * file itself. Refused with KB_EINVAL when another claim holds it, this process's own
 * included (the message names the holder and PATH.lock, and says "not DOING"; NULL:
 * "writing to it"); KB_EIO when the lock file cannot be created (the system's reason
 * named: the directory missing or not writable). */
int kb_claim_take(const char *path, int kind, const char *doing, kb_claim **out);
/* After a fork: this process is the holder (its pid into the lock file). */
void kb_claim_here(kb_claim *c);
/* End the claim. Only the process the lock file names removes the lock file; any
 * other sharing the claim (a forked child) just closes its descriptor. */
void kb_claim_free(kb_claim *c);

/* Who holds PATH's claim: 1 (and *h) when a claim holds it, 0 when none does (no lock
 * file, or one a dead holder left), or a status. Takes nothing. */
int kb_claim_holder_of(const char *path, kb_claim_holder *h);
/* 1 when h is this process (a writer that also reads, a recorder opened by the program
 * that claimed its file). */
int kb_claim_is_ours(const kb_claim_holder *h);
/* "being recorded by kneebenchd, pid N" / "being written by kneebench-import, pid N". */
const char *kb_claim_describe(const kb_claim_holder *h, char *buf, unsigned long len);
/* The refusal of a second writer: sets "PATH is being recorded by kneebenchd, pid N
 * (it holds PATH.lock): not DOING (...)" and returns KB_EINVAL. */
int kb_claim_refuse(const char *path, const kb_claim_holder *h, const char *doing);

/* Readers of a file being recorded, and the recorder's moments out of SWMR writing.
 * HDF5 1.10 lets a recorder change attributes and create runs only outside SWMR
 * writing, in place: metadata freed, moved and rewritten (the global heap of the
 * string attributes, /runs' link index), under any reader that has the file open and
 * follows its old addresses ("address of object past end of allocation"). So kneebench
 * readers hold a shared reading lock (a byte of PATH.lock) while they have a live file
 * open, and the recorder takes it exclusive for those moments: it shuts a gate first,
 * so that no new reader comes, waits for the readers in it to leave, at most wait_s,
 * and then goes ahead whether or not they have (a reader can delay a run boundary,
 * never stop it). Readers never wait here: they try again. */

/* Reader: 1 and *fd holding the reading lock (kb_claim_read_unlock), 0 when the
 * recorder is editing now or there is no lock file (try again; ask
 * kb_claim_holder_of whether the recording ended), or a status. */
int kb_claim_read_lock(const char *path, int *fd);
void kb_claim_read_unlock(int fd);
/* Recorder: a descriptor of PATH.lock to edit with (-1: none; every call below is then
 * a no-op); the edit lock, 1 when the readers have left, 0 when wait_s ran out first;
 * and its end. */
int kb_claim_edit_open(const char *path);
int kb_claim_edit_lock(int fd, double wait_s);
void kb_claim_edit_unlock(int fd);

/* For writers that may run inside a program that already claimed the file (a recorder
 * opened by kneebenchd, kb_file opened for writing by the program recording it): take
 * a claim of kind into *out, or, when this process already holds PATH's claim, leave
 * *out NULL and succeed. A claim held by another process is refused as by
 * kb_claim_take, `doing` saying what was refused ("writing to it"). */
int kb_claim_ensure(const char *path, int kind, const char *doing, kb_claim **out);

#ifdef __cplusplus
}
#endif
#endif
