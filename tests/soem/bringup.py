#!/usr/bin/env python3
"""Bring the software EtherCAT drive (`sea ethercat-device`) up with SOEM.

Usage: bringup.py IFNAME   (root; the device answers on the other end of IFNAME)

Setup (root; pysoem's wheel carries SOEM):
    python3 -m venv soem-venv && soem-venv/bin/pip install pysoem   (from the repository root)
    ip netns add sm; ip netns add sd
    ip link add ecm type veth peer name ecd
    ip link set ecm netns sm; ip link set ecd netns sd
    ip netns exec sm ip link set ecm up; ip netns exec sd ip link set ecd up
    ip netns exec sd target/release/sea ethercat-device --interface ecd &
    ip netns exec sm soem-venv/bin/python tests/soem/bringup.py ecm

SOEM through pysoem: config_init (one device, its SII identity), SDO uploads
of 0x1000, 0x6060 and the PDO mapping objects (and of a missing object, which
must come back as an SDO abort) (0x1C00, 0x1C12/0x1C13 and the
PDOs they assign), a download of 0x6060 = 10 (CST), config_dc, config_map,
Safe-Op, SYNC0 at the device's cycle time, Op, 500 cycles of process data
that take the CiA 402 state machine to Operation enabled and then apply a
small target torque, then Init. Every cycle that comes back has the working
counter SOEM expects (outputsWKC * 2 + inputsWKC) and correct process data
(no error code, a valid state, the torque of the exchange before); a cycle
lost to a host stall longer than the receive timeout is counted, and only
more than a few of them fail. Prints one JSON line; exit code 0 only if
every check passed.
"""

import json
import struct
import sys
import time

import pysoem

CYCLES = 500
CYCLE_S = 0.0005  # the device's period (config timing.sample_period_s)
STATE_WAIT_S = 2.0  # bound on each AL transition
# How long receive_processdata waits for a cycle's frame, us. The frame's
# round trip is ~0.1 ms on the veth pair, but this process or the device's
# can be descheduled for tens of ms on a shared VM (each vCPU stalls 1-7 ms
# about ten times a minute, sometimes 10-40 ms): 2 ms lost cycles there.
# 100 ms outlasts such a stall and stays below the device's 100 ms
# process-data watchdog plus a period.
RECEIVE_TIMEOUT_US = 100_000
# Cycles whose frame may still come back too late (a stall beyond the receive
# timeout): counted and reported, never a wrong answer. More than this many
# is not a host stall but a device that does not answer.
MAX_LOST_CYCLES = 10
# Target torque from this cycle on (Operation enabled since cycle ~41), per
# mille of the rated torque: the device reports it back as 0x6077 from the
# exchange after the one that brought it.
TORQUE_FROM_CYCLE = 60
TARGET_TORQUE = 100
# SOEM's own bring-up timeouts, us (pysoem.settings.timeouts; SOEM's
# defaults are ret 2 ms, safe/eeprom/tx_mailbox 20 ms): each must outlast a
# host stall of tens of ms, as drive-io's bring-up timeouts do
# ([drive.ethercat] bring_up_*_timeout_ms). `ret` is one frame's wait before
# SOEM resends it, the others bound a whole operation.
SOEM_TIMEOUTS_US = {"ret": 50_000, "safe": 250_000, "eeprom": 250_000, "tx_mailbox": 250_000, "rx_mailbox": 1_000_000}
STATES = {
    pysoem.INIT_STATE: "INIT",
    pysoem.PREOP_STATE: "PRE-OP",
    pysoem.SAFEOP_STATE: "SAFE-OP",
    pysoem.OP_STATE: "OP",
}


def u(fmt, data):
    return struct.unpack("<" + fmt, data)[0]


def cia402_state(sw):
    """The CiA 402 state a statusword shows."""
    if sw & 0x4F == 0x00:
        return "not ready to switch on"
    if sw & 0x4F == 0x40:
        return "switch on disabled"
    if sw & 0x6F == 0x21:
        return "ready to switch on"
    if sw & 0x6F == 0x23:
        return "switched on"
    if sw & 0x6F == 0x27:
        return "operation enabled"
    if sw & 0x6F == 0x07:
        return "quick stop active"
    if sw & 0x4F == 0x0F:
        return "fault reaction active"
    if sw & 0x4F == 0x08:
        return "fault"
    return f"unknown {sw:#06x}"


def main(ifname):
    out = {"interface": ifname, "pysoem": pysoem.__version__, "checks": {}, "errors": []}
    checks = out["checks"]

    def check(name, ok, detail=None):
        checks[name] = bool(ok)
        if not ok and detail is not None:
            out["errors"].append(f"{name}: {detail}")
        return ok

    def wait_state(want, cycle=False):
        """Poll until every device is in `want` (cycling process data meanwhile if asked)."""
        deadline = time.monotonic() + STATE_WAIT_S
        while True:
            if cycle:
                m.send_processdata()
                m.receive_processdata(RECEIVE_TIMEOUT_US)
            if m.read_state() == want:
                return True
            if time.monotonic() > deadline:
                return False
            time.sleep(CYCLE_S)

    def al_report(s):
        m.read_state()  # refreshes every device's state and AL status code
        return f"state {s.state:#04x}, AL status code {s.al_status:#06x} ({pysoem.al_status_code_to_string(s.al_status)})"

    for name, us in SOEM_TIMEOUTS_US.items():
        setattr(pysoem.settings.timeouts, name, us)
    out["soem_timeouts_us"] = {name: getattr(pysoem.settings.timeouts, name) for name in SOEM_TIMEOUTS_US}
    m = pysoem.Master()
    m.open(ifname)
    try:
        n = m.config_init()
        out["found"] = n
        if not check("config_init", n == 1, f"found {n} devices, want 1"):
            return out
        s = m.slaves[0]
        out["identity"] = {
            "name": s.name,
            "vendor_id": f"{s.man:#010x}",
            "product_code": f"{s.id:#010x}",
            "revision": s.rev,
        }
        check(
            "identity",
            s.man == 0x0000_0ACE and s.id == 0x5EA0_0402 and s.name == "sea software CiA 402 drive",
            out["identity"],
        )
        check("pre_op", wait_state(pysoem.PREOP_STATE), al_report(s))

        sdo = {}
        try:
            sdo["0x1000"] = f"{u('I', s.sdo_read(0x1000, 0)):#010x}"
            sdo["0x1008"] = s.sdo_read(0x1008, 0).decode()
            sdo["0x1018"] = [f"{u('I', s.sdo_read(0x1018, i)):#x}" for i in range(1, 5)]
            sdo["0x6060"] = u("b", s.sdo_read(0x6060, 0))
            s.sdo_write(0x6060, 0, struct.pack("<b", 10))
            sdo["0x6060_after_write"] = u("b", s.sdo_read(0x6060, 0))
            try:
                s.sdo_read(0x2FFF, 0)
                sdo["0x2FFF"] = "read"
            except pysoem.SdoError as e:
                sdo["0x2FFF"] = f"abort {e.abort_code:#010x}"
            except Exception as e:  # noqa: BLE001 (reported in the summary)
                sdo["0x2FFF"] = repr(e)
            check("sdo_abort", sdo["0x2FFF"] == "abort 0x06020000", sdo["0x2FFF"])
            nsm = u("B", s.sdo_read(0x1C00, 0))
            sdo["0x1C00"] = [u("B", s.sdo_read(0x1C00, i)) for i in range(1, nsm + 1)]
            mapping = {}
            for assign in (0x1C12, 0x1C13):
                pdos = [u("H", s.sdo_read(assign, i)) for i in range(1, u("B", s.sdo_read(assign, 0)) + 1)]
                mapping[f"{assign:#06x}"] = [f"{p:#06x}" for p in pdos]
                for p in pdos:
                    k = u("B", s.sdo_read(p, 0))
                    mapping[f"{p:#06x}"] = [f"{u('I', s.sdo_read(p, i)):#010x}" for i in range(1, k + 1)]
            sdo["mapping"] = mapping
            check("sdo_device_type", sdo["0x1000"] == "0x00020192", sdo["0x1000"])
            sii = [f"{s.man:#x}", f"{s.id:#x}", s.name]
            coe = sdo["0x1018"][:2] + [sdo["0x1008"]]
            check("sii_matches_coe_identity", sii == coe, f"SII {sii}, CoE {coe}")
            check("sdo_mode", sdo["0x6060_after_write"] == 10, sdo["0x6060_after_write"])
            check("sdo_sm_types", sdo["0x1C00"] == [1, 2, 3, 4], sdo["0x1C00"])
        except Exception as e:  # noqa: BLE001 (reported in the summary)
            check("sdo", False, repr(e))
        out["sdo"] = sdo

        has_dc = m.config_dc()
        out["dc"] = bool(has_dc)
        try:
            out["iomap_bytes"] = m.config_map()
            check("config_map", True)
        except Exception as e:  # noqa: BLE001
            check("config_map", False, repr(e))
            return out
        out["outputs_bytes"], out["inputs_bytes"] = len(s.output), len(s.input)
        out["expected_wkc"] = m.expected_wkc
        check("process_image", (len(s.output), len(s.input)) == (4, 18), (len(s.output), len(s.input)))
        check("expected_wkc", m.expected_wkc == 3, m.expected_wkc)

        check("safe_op", wait_state(pysoem.SAFEOP_STATE, cycle=True), al_report(s))
        if has_dc:
            s.dc_sync(True, int(CYCLE_S * 1e9))
        m.send_processdata()
        m.receive_processdata(RECEIVE_TIMEOUT_US)
        m.state = pysoem.OP_STATE
        m.write_state()
        if not check("op", wait_state(pysoem.OP_STATE, cycle=True), al_report(s)):
            return out

        # Each cycle either comes back with the expected working counter and
        # correct process data, or (a host stall beyond the receive timeout)
        # not at all: a lost cycle, counted. A frame that comes back wrong fails.
        wkcs, lost, bad_data = {}, [], []
        sw = 0
        for k in range(CYCLES):
            # CiA 402: shutdown, switch on, enable operation; then a small target torque.
            controlword = 0x06 if k < 20 else 0x07 if k < 40 else 0x0F
            torque = TARGET_TORQUE if k >= TORQUE_FROM_CYCLE else 0
            s.output = struct.pack("<Hh", controlword, torque)
            m.send_processdata()
            wkc = m.receive_processdata(RECEIVE_TIMEOUT_US)
            wkcs[wkc] = wkcs.get(wkc, 0) + 1
            if wkc < 0:
                lost.append(k)  # no frame back within the timeout
            elif wkc == m.expected_wkc:
                sw, _pos, _vel, actual, _link, error = struct.unpack("<HiihiH", s.input)
                state = cia402_state(sw)
                # The torque of the exchange before (the device's inputs are
                # measured after it); if that frame was lost, the device may or
                # may not have had it.
                want = {TARGET_TORQUE if k > TORQUE_FROM_CYCLE else 0}
                if k - 1 == TORQUE_FROM_CYCLE and lost and lost[-1] == k - 1:
                    want = {0, TARGET_TORQUE}
                ok = error == 0 and not state.startswith(("fault", "unknown")) and actual in want
                if k > TORQUE_FROM_CYCLE:
                    ok = ok and state == "operation enabled"
                if not ok:
                    bad_data.append({"cycle": k, "statusword": f"{sw:#06x}", "torque": actual, "error": error})
            time.sleep(CYCLE_S)
        out["cycles"] = CYCLES
        out["wkc_counts"] = {str(k): v for k, v in sorted(wkcs.items())}
        out["answered"] = wkcs.get(m.expected_wkc, 0)
        out["lost_cycles"] = lost
        out["statusword"] = f"{sw:#06x}"
        out["cia402"] = cia402_state(sw)
        statusword, position, velocity, torque, link, error = struct.unpack("<HiihiH", s.input)
        out["inputs"] = {"position": position, "velocity": velocity, "torque": torque, "link": link, "error": error}
        wrong = {w: n for w, n in wkcs.items() if w >= 0 and w != m.expected_wkc}
        check("wkc", not wrong, f"cycles answered with a wrong working counter: {wrong}")
        check("lost_cycles", len(lost) <= MAX_LOST_CYCLES, f"{len(lost)} of {CYCLES} cycles lost: {lost}")
        check("process_data", not bad_data, bad_data[:5])
        check("still_op", m.read_state() == pysoem.OP_STATE, al_report(s))
        check("cia402_enabled", out["cia402"] == "operation enabled", out["cia402"])

        m.state = pysoem.INIT_STATE
        m.write_state()
        check("init", wait_state(pysoem.INIT_STATE), al_report(s))
        return out
    finally:
        m.close()


if __name__ == "__main__":
    if len(sys.argv) != 2:
        sys.exit(__doc__)
    try:
        result = main(sys.argv[1])
    except Exception as e:  # noqa: BLE001
        result = {"interface": sys.argv[1], "checks": {}, "errors": [repr(e)]}
    result["passed"] = bool(result["checks"]) and all(result["checks"].values()) and not result["errors"]
    print(json.dumps(result))
    sys.exit(0 if result["passed"] else 1)
