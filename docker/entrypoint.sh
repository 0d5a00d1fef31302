#!/bin/sh
# Container entry point: size the thread pools to the CPUs the container is given, then run
# fertility-usd. The CPU count comes from the cgroup quota (Kubernetes/Docker --cpus), else nproc.
# USD's PXR_WORK_THREAD_LIMIT is exported only if setting it leaves stdout clean (USD prints a
# banner when it is set: on stderr in the USD this image ships, checked here at start-up, so a
# build that prints it on stdout never corrupts `inspect --json` or other piped output).
# The cgroup files are read under FERTILITY_CGROUP_ROOT (default /sys/fs/cgroup): the same root
# fertility-usd reads the memory limit from (memory.max) for its memory budget.
set -eu
cg="${FERTILITY_CGROUP_ROOT:-/sys/fs/cgroup}"
cpus=""
if [ -r "$cg/cpu.max" ]; then
    read -r quota period < "$cg/cpu.max" || true
    if [ "${quota:-max}" != "max" ] && [ -n "${period:-}" ]; then
        cpus=$(( (quota + period - 1) / period ))
    fi
fi
[ -n "$cpus" ] || cpus=$(nproc 2>/dev/null || echo 1)
[ "$cpus" -ge 1 ] 2>/dev/null || cpus=1
export FERTILITY_THREADS="${FERTILITY_THREADS:-$cpus}"
if [ -z "${PXR_WORK_THREAD_LIMIT:-}" ]; then
    if [ "$(PXR_WORK_THREAD_LIMIT="$cpus" python -c 'from pxr import Usd' 2>/dev/null | wc -c)" -eq 0 ]; then
        export PXR_WORK_THREAD_LIMIT="$cpus"
    fi
fi
exec fertility-usd "$@"
