/* An LD_PRELOAD shim for the output fault tests (tests/test_output_faults.cpp):
 * a disk that fills up at the N-th write, whoever writes (our checked
 * streams, libhdf5, libpng, OpenCV's encoders).
 *
 *   SS_FAULT_FAIL_AT=N      the N-th counted write and every later one fail with ENOSPC
 *   SS_FAULT_COUNT_FILE=F   at exit, the number of counted writes is written to F
 *
 * Counted: write, pwrite, pwrite64, writev and fwrite on a regular file whose
 * descriptor is above 2 (the test's own redirections of stdout and stderr are
 * not the command's outputs). glibc's stdio flushes through its internal
 * write, which no shim can see, so fwrite is counted at the call. */
#define _GNU_SOURCE
#include <dlfcn.h>
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <sys/uio.h>
#include <unistd.h>

static long counted = 0;
static long fail_at = -1;

static void init_once(void) {
  static int done = 0;
  if (done) return;
  done = 1;
  const char* f = getenv("SS_FAULT_FAIL_AT");
  if (f && *f) fail_at = atol(f);
}

/* 1: this write fails (errno set); 0: it goes through. */
static int fault(int fd) {
  init_once();
  struct stat st;
  if (fd <= 2 || fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) return 0;
  ++counted;
  if (fail_at > 0 && counted >= fail_at) {
    errno = ENOSPC;
    return 1;
  }
  return 0;
}

typedef ssize_t (*write_fn)(int, const void*, size_t);
typedef ssize_t (*pwrite_fn)(int, const void*, size_t, off_t);
typedef ssize_t (*pwrite64_fn)(int, const void*, size_t, off64_t);
typedef ssize_t (*writev_fn)(int, const struct iovec*, int);
typedef size_t (*fwrite_fn)(const void*, size_t, size_t, FILE*);
#define REAL(name) static name##_fn real_##name; if (!real_##name) real_##name = (name##_fn)dlsym(RTLD_NEXT, #name)

ssize_t write(int fd, const void* buf, size_t n) {
  REAL(write);
  if (fault(fd)) return -1;
  return real_write(fd, buf, n);
}

ssize_t pwrite(int fd, const void* buf, size_t n, off_t off) {
  REAL(pwrite);
  if (fault(fd)) return -1;
  return real_pwrite(fd, buf, n, off);
}

ssize_t pwrite64(int fd, const void* buf, size_t n, off64_t off) {
  REAL(pwrite64);
  if (fault(fd)) return -1;
  return real_pwrite64(fd, buf, n, off);
}

ssize_t writev(int fd, const struct iovec* iov, int cnt) {
  REAL(writev);
  if (fault(fd)) return -1;
  return real_writev(fd, iov, cnt);
}

size_t fwrite(const void* p, size_t size, size_t n, FILE* f) {
  REAL(fwrite);
  if (n > 0 && size > 0 && fault(fileno(f))) return 0;
  return real_fwrite(p, size, n, f);
}

__attribute__((destructor)) static void report_count(void) {
  const char* path = getenv("SS_FAULT_COUNT_FILE");
  if (!path || !*path) return;
  char line[32];
  const int len = snprintf(line, sizeof line, "%ld\n", counted);
  const int fd = open(path, O_WRONLY | O_CREAT | O_TRUNC, 0644);
  if (fd < 0) return;
  REAL(write);
  if (real_write(fd, line, (size_t)len) < 0) { /* nothing to report it to */ }
  close(fd);
}
