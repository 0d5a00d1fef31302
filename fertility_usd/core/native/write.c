/* write kernels of fertility_usd.core.native (see module.c for the rules every kernel keeps).
 *
 * fu_flush_start / fu_flush_stop: a thread that starts the disk on a layer while USD exports it
 * (usd/write.py _export_checked). USD's Export holds the GIL for its whole run and writes into a
 * temporary file of its own (TfSafeOutputFile: "<tmp stem>.XXXXXX", renamed to tmp at the end),
 * so the fsync that must follow only began once the whole file was in the page cache. This
 * thread, which needs no GIL, finds that file in its folder as soon as it exists and asks the
 * kernel every few ms to write out what is dirty (sync_file_range(SYNC_FILE_RANGE_WRITE): start
 * the writeback, wait for nothing), so the disk works during the export and the fsync has less
 * left to do. It only reads the file's name and its page cache: the bytes are USD's.
 * Linux only (sync_file_range); elsewhere fu_flush_start returns NULL and nothing runs. */
#define _GNU_SOURCE
#include <stdint.h>

#ifdef __linux__
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <pthread.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

struct flusher {
    pthread_t thread;
    pthread_mutex_t lock;
    pthread_cond_t wake;
    int stop;
    int64_t interval_ns;
    int64_t lag;
    int64_t flushes; /* sync_file_range calls made on the file found: for the caller's tests */
    char *dir;
    char *prefix;
    size_t prefix_len;
};

/* the file in f->dir whose name starts with f->prefix (the export's temporary file, or tmp
 * itself once renamed: the same inode), opened read-only; -1 when there is none yet */
static int find_file(struct flusher *f)
{
    DIR *d = opendir(f->dir);
    if (d == NULL)
        return -1;
    int fd = -1;
    struct dirent *e;
    while (fd < 0 && (e = readdir(d)) != NULL) {
        if (strncmp(e->d_name, f->prefix, f->prefix_len) != 0 || e->d_name[f->prefix_len] == '\0')
            continue;
        fd = openat(dirfd(d), e->d_name, O_RDONLY | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK);
    }
    closedir(d);
    return fd;
}

#define CHUNK ((int64_t)4 << 20)

static int stopping(struct flusher *f)
{
    pthread_mutex_lock(&f->lock);
    int stop = f->stop;
    pthread_mutex_unlock(&f->lock);
    return stop;
}

static void *run(void *arg)
{
    struct flusher *f = arg;
    int fd = -1;
    int64_t done = 0;
    pthread_mutex_lock(&f->lock);
    while (!f->stop) {
        pthread_mutex_unlock(&f->lock);
        if (fd < 0)
            fd = find_file(f);
        struct stat st;
        if (fd >= 0 && fstat(fd, &st) == 0) {
            /* the pages well behind the writer only: those near its end may still be written */
            int64_t end = ((int64_t)st.st_size - f->lag) & ~(int64_t)4095;
            /* in steps of CHUNK: a call blocks while the device's queue is full, and a stop
             * waits for the call under way */
            while (end > done && !stopping(f)) {
                int64_t n = end - done < CHUNK ? end - done : CHUNK;
                if (sync_file_range(fd, done, n, SYNC_FILE_RANGE_WRITE) != 0)
                    break;
                done += n;
                f->flushes++;
            }
        }
        struct timespec until;
        clock_gettime(CLOCK_MONOTONIC, &until);
        until.tv_nsec += f->interval_ns % 1000000000;
        until.tv_sec += f->interval_ns / 1000000000 + until.tv_nsec / 1000000000;
        until.tv_nsec %= 1000000000;
        pthread_mutex_lock(&f->lock);
        while (!f->stop && pthread_cond_timedwait(&f->wake, &f->lock, &until) != ETIMEDOUT)
            ;
    }
    pthread_mutex_unlock(&f->lock);
    if (fd >= 0)
        close(fd);
    return NULL;
}

static void release(struct flusher *f)
{
    free(f->dir);
    free(f->prefix);
    free(f);
}

/* Start flushing the file of folder dir whose name begins with prefix, every interval_us
 * microseconds, until fu_flush_stop. Returns the handle for fu_flush_stop, or NULL (nothing
 * started: out of memory or no thread). */
void *fu_flush_start(const char *dir, const char *prefix, int64_t interval_us, int64_t lag)
{
    struct flusher *f = calloc(1, sizeof *f);
    if (f == NULL)
        return NULL;
    f->lag = lag > 0 ? lag : 0;
    f->dir = strdup(dir);
    f->prefix = strdup(prefix);
    if (f->dir == NULL || f->prefix == NULL) {
        release(f);
        return NULL;
    }
    f->prefix_len = strlen(prefix);
    f->interval_ns = (interval_us > 0 ? interval_us : 1) * 1000;
    pthread_condattr_t attr;
    int ok = pthread_condattr_init(&attr) == 0;
    ok = ok && pthread_condattr_setclock(&attr, CLOCK_MONOTONIC) == 0;
    ok = ok && pthread_cond_init(&f->wake, &attr) == 0;
    if (ok && pthread_mutex_init(&f->lock, NULL) != 0) {
        pthread_cond_destroy(&f->wake);
        ok = 0;
    }
    pthread_condattr_destroy(&attr);
    if (!ok) {
        release(f);
        return NULL;
    }
    if (pthread_create(&f->thread, NULL, run, f) != 0) {
        pthread_mutex_destroy(&f->lock);
        pthread_cond_destroy(&f->wake);
        release(f);
        return NULL;
    }
    return f;
}

/* Stop the thread of fu_flush_start and wait for it (its file closed), free the handle.
 * Returns how many flushes it made (0: it never found the file). */
int64_t fu_flush_stop(void *handle)
{
    struct flusher *f = handle;
    if (f == NULL)
        return 0;
    pthread_mutex_lock(&f->lock);
    f->stop = 1;
    pthread_cond_signal(&f->wake);
    pthread_mutex_unlock(&f->lock);
    pthread_join(f->thread, NULL);
    int64_t flushes = f->flushes;
    pthread_mutex_destroy(&f->lock);
    pthread_cond_destroy(&f->wake);
    release(f);
    return flushes;
}

#else

void *fu_flush_start(const char *dir, const char *prefix, int64_t interval_us, int64_t lag)
{
    (void)lag;
    (void)dir;
    (void)prefix;
    (void)interval_us;
    return 0;
}

int64_t fu_flush_stop(void *handle)
{
    (void)handle;
    return 0;
}

#endif

/* Triangles [s, e) of core.skin.corner_values' gather: out (T, 3, width) float64 gets, for each
 * corner, row r of values (float32 when f32, else float64; rows row_stride apart, width values
 * each): r = map[3t + k] (per_corner) or map[t], through idx (n_idx entries) when idx is not
 * NULL. float32 -> float64 is exact, so the bits are those of numpy's conversion then gather.
 * Returns 0, or 1 when an element or a row is out of range (the caller runs numpy, which
 * raises). */
int64_t fu_corner_gather(int64_t s, int64_t e, const int64_t *map, int64_t per_corner, const int64_t *idx,
                         int64_t n_idx, const void *values, int64_t f32, int64_t n_values, int64_t row_stride,
                         int64_t width, double *out)
{
    const float *vf = values;
    const double *vd = values;
    for (int64_t t = s; t < e; t++) {
        for (int64_t k = 0; k < 3; k++) {
            int64_t r = per_corner ? map[3 * t + k] : map[t];
            if (idx != NULL) {
                if (r < 0 || r >= n_idx)
                    return 1;
                r = idx[r];
            }
            if (r < 0 || r >= n_values)
                return 1;
            double *o = out + (3 * t + k) * width;
            if (f32)
                for (int64_t j = 0; j < width; j++)
                    o[j] = (double)vf[r * row_stride + j];
            else
                for (int64_t j = 0; j < width; j++)
                    o[j] = vd[r * row_stride + j];
        }
    }
    return 0;
}

/* Hairs [s, e) of pipeline.layer_content's per-root arrays, from tri (H,) into the T
 * triangles and bary (H, 3) float64: sf = tri_face[tri] (int64), stri = tri_fan[tri] (int32),
 * sb = bary's weights of fan corners j+1, j+2 (swapped for a left-handed skin), and, when
 * corners (T, 3, 2) float64 is not NULL, st = the corners interpolated at bary as np.einsum
 * sums them (from 0, corner 0 first). Returns 0, or 1 when a triangle is out of range. */
int64_t fu_root_content(int64_t s, int64_t e, const int64_t *tri, const double *bary, int64_t T,
                        const int64_t *tri_face, const int32_t *tri_fan, int64_t left_handed,
                        const double *corners, int64_t *sf, int32_t *stri, double *sb, double *st)
{
    for (int64_t h = s; h < e; h++)
        if (tri[h] < 0 || tri[h] >= T)
            return 1;
    for (int64_t h = s; h < e; h++) {
        int64_t t = tri[h];
        const double *b = bary + 3 * h;
        sf[h] = tri_face[t];
        stri[h] = tri_fan[t];
        sb[2 * h] = left_handed ? b[2] : b[1];
        sb[2 * h + 1] = left_handed ? b[1] : b[2];
        if (corners != NULL) {
            const double *c = corners + 6 * t;
            for (int j = 0; j < 2; j++) {
                double acc = 0.0;
                acc = acc + b[0] * c[j];
                acc = acc + b[1] * c[2 + j];
                acc = acc + b[2] * c[4 + j];
                st[2 * h + j] = acc;
            }
        }
    }
    return 0;
}
