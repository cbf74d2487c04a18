#!/usr/bin/env bash
# The database tests run against the PostgreSQL on 127.0.0.1:5432 (database "test"). Make sure it
# answers; start the local cluster if it does not (the machine's services start it normally).
set -u
ready() { pg_isready -q -h 127.0.0.1 -p 5432 2>/dev/null || python3 - <<'PY' 2>/dev/null
import socket, sys
s = socket.socket(); s.settimeout(1)
sys.exit(0 if s.connect_ex(("127.0.0.1", 5432)) == 0 else 1)
PY
}
ready && exit 0
if command -v pg_ctlcluster >/dev/null && [ -d /etc/postgresql ]; then
  echo "PostgreSQL is not answering on 127.0.0.1:5432; starting the local cluster" >&2
  pg_ctlcluster --skip-systemctl-redirect "$(ls /etc/postgresql | head -n1)" main start || true
fi
for _ in $(seq 1 30); do ready && exit 0; sleep 1; done
echo "error: PostgreSQL is not reachable on 127.0.0.1:5432 (database 'test', trust auth); the database tests need it" >&2
exit 1
