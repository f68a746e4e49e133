#!/usr/bin/env bash
# Count the packets a bench sends onto a LAN (docs/bus.md, "Figures"), in a throwaway network
# namespace whose only non-loopback interface is a veth "LAN": nothing else of this machine
# sends there.  Needs root (ip netns).  Prints: idle, the default bench, stock udp_multicast.
#   sudo bash scripts/bench_leak_check.sh [SECONDS]
set -euo pipefail
cd "$(dirname "$0")/.."
S=${S:-.venv/bin/sma-hil}; D=${1:-4}; NS=leak$$
cleanup() { ip netns del "$NS" 2>/dev/null || true; ip link del "$NS-a" 2>/dev/null || true; }
trap cleanup EXIT
ip netns add "$NS"
# IPv6 off in there: its router solicitations and MLD reports were the idle background
ip netns exec "$NS" sysctl -qw net.ipv6.conf.all.disable_ipv6=1 net.ipv6.conf.default.disable_ipv6=1
ip link add "$NS-a" type veth peer name "$NS-b"
ip link set "$NS-b" netns "$NS"
ip netns exec "$NS" ip addr add 10.77.0.2/24 dev "$NS-b"
ip netns exec "$NS" ip link set "$NS-b" up
ip netns exec "$NS" ip link set lo up
ip netns exec "$NS" ip route add default via 10.77.0.1
ip link set "$NS-a" up
tx() { ip netns exec "$NS" cat "/sys/class/net/$NS-b/statistics/tx_packets"; }
sleep 2; a=$(tx); sleep $((D + 2)); b=$(tx); echo "idle $((D + 2)) s: $((b - a)) packets"
a=$(tx); ip netns exec "$NS" "$S" run --duration "$D" --quiet; b=$(tx)
echo "sma-hil run --duration $D (default bench, sma_local): $((b - a)) packets"
a=$(tx); ip netns exec "$NS" "$S" run --duration "$D" --quiet --set bus.interface=udp_multicast \
    --set 'bus.channel="239.74.163.2"' --set 'bus.kwargs={port=43999}' || true; b=$(tx)
echo "the same on stock udp_multicast: $((b - a)) packets"
