"""Control-path latency on the wire: AF_PACKET on lo with kernel timestamps. For each
companion link (the relay's listen port), the time from a LOCAL_POSITION_NED datagram
arriving for the companion to the next MANUAL_CONTROL datagram it sends (each sample
answered once). Run as root: sniff.py SECONDS PORT_A [PORT_B ...]"""
import socket, struct, sys, time, json

SO_TIMESTAMPNS = 35
secs = float(sys.argv[1])
ports = [int(p) for p in sys.argv[2:]]
s = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(0x0003))
s.bind(("lo", 0))
s.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 24)
state = {p: {"rx": None, "answered": True, "lat": []} for p in ports}
end = time.time() + secs
while time.time() < end:
    data, anc, flags, addr = s.recvmsg(65536, 64)
    if addr[2] == socket.PACKET_OUTGOING:
        continue
    ts = None
    for lvl, typ, d in anc:
        if lvl == socket.SOL_SOCKET and typ == SO_TIMESTAMPNS:
            sec, ns = struct.unpack("qq", d[:16])
            ts = sec + ns * 1e-9
    if ts is None or len(data) < 14 + 20 + 8 + 10:
        continue
    if struct.unpack("!H", data[12:14])[0] != 0x0800:
        continue
    ihl = (data[14] & 0x0F) * 4
    if data[14 + 9] != 17:
        continue
    u = 14 + ihl
    sport, dport = struct.unpack("!HH", data[u:u + 4])
    pl = data[u + 8:]
    # every MAVLink 2 frame in the datagram
    i = 0
    ids = []
    while i + 10 <= len(pl) and pl[i] == 0xFD:
        ln = pl[i + 1]
        ids.append(pl[i + 7] | pl[i + 8] << 8 | pl[i + 9] << 16)
        i += 12 + ln + (13 if pl[i + 2] & 1 else 0)
    if sport in state and 32 in ids:  # relay -> companion: LOCAL_POSITION_NED
        st = state[sport]
        st["rx"] = ts
        st["answered"] = False
    elif dport in state and 69 in ids:  # companion -> relay: MANUAL_CONTROL
        st = state[dport]
        if st["rx"] is not None and not st["answered"]:
            st["lat"].append((ts - st["rx"]) * 1e3)
            st["answered"] = True
out = {}
for p, st in state.items():
    lat = sorted(st["lat"])
    n = len(lat)
    if n == 0:
        out[p] = None
        continue
    q = lambda x: lat[min(n - 1, int(x * n))]
    out[p] = {"samples": n, "p50_ms": q(0.5), "p99_ms": q(0.99), "p999_ms": q(0.999), "max_ms": lat[-1]}
print(json.dumps(out, indent=1))
