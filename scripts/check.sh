#!/usr/bin/env bash
# What CI runs, for running locally before a push.
exec "$(dirname "$0")/../.ci/run"
