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
