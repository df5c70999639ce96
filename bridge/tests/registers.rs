//! The register map's state machine without a network: the command counter's edge, the
//! exception codes of bad reads and writes, word order, a result that appears whole
//! with one data-ready step, overlapping commands (answers in command order, the
//! acknowledge counter never going back, `busy` in the answer log only, bridge-made
//! answers marked), the picks in each slot's flags and visible registers, and a register
//! code for every reason the daemon gives.

use dcspose_bridge::registers::*;
use tokio_modbus::ExceptionCode;

fn idle(slots: u16, order: WordOrder) -> Registers {
    let mut r = Registers::new(slots, order);
    r.set_fault(Fault::None);
    r
}

fn at(r: &Registers, a: u16) -> u16 {
    r.read(a, 1).unwrap()[0]
}

fn f32_at(r: &Registers, a: u16, order: WordOrder) -> f32 {
    let w = r.read(a, 2).unwrap();
    f32::from_bits(order.join([w[0], w[1]]))
}

#[test]
fn a_new_counter_value_is_one_command_with_its_parameters() {
    let order = WordOrder::LowFirst;
    let mut r = idle(2, order);
    // Parameters first: no command while the counter stays.
    assert_eq!(r.write(PART, &[2, 1, 10, 20, 30, 40]).unwrap(), None);
    let mut flange = vec![1u16];
    for v in [500.0f32, -20.5, 300.0, 180.0, 0.0, 90.0, 0.0] {
        flange.extend(order.split(v.to_bits()));
    }
    assert_eq!(r.write(FLANGE_VALID, &flange).unwrap(), None);
    let cmd = r.write(CMD, &[7]).unwrap().expect("a command");
    assert_eq!(cmd.counter, 7);
    assert_eq!(cmd.part, 2);
    assert_eq!(cmd.roi, Some([10, 20, 30, 40]));
    assert_eq!(
        cmd.flange,
        Some([500.0, -20.5, 300.0, 180.0, 0.0, 90.0, 0.0])
    );
    // The same value again is no edge.
    assert_eq!(r.write(CMD, &[7]).unwrap(), None);
    // One write with counter and parameters: the whole write lands first.
    let cmd = r.write(CMD, &[8, 0, 0]).unwrap().unwrap();
    assert_eq!((cmd.part, cmd.roi), (0, None));
    assert_eq!(r.state(), State::Idle);
    r.begin(&cmd).unwrap();
    assert_eq!(at(&r, STATE), State::Busy as u16);
}

#[test]
fn bad_addresses_values_and_read_only_writes_are_exceptions() {
    let mut r = idle(4, WordOrder::HighFirst);
    let end = SLOTS + 4 * SLOT_LEN;
    assert_eq!(
        r.read(PLC_END - 1, 2),
        Err(ExceptionCode::IllegalDataAddress)
    );
    assert_eq!(r.read(50, 1), Err(ExceptionCode::IllegalDataAddress));
    assert_eq!(r.read(end - 1, 2), Err(ExceptionCode::IllegalDataAddress));
    assert!(r.read(ACK, end - ACK).is_ok());
    assert_eq!(r.read(ACK, 0), Err(ExceptionCode::IllegalDataValue));
    assert_eq!(r.write(ACK, &[1]), Err(ExceptionCode::IllegalDataAddress));
    assert_eq!(
        r.write(PLC_END - 1, &[0, 0]),
        Err(ExceptionCode::IllegalDataAddress)
    );
    // A flag other than 0/1 is refused and nothing of that write lands (nor its counter).
    assert_eq!(
        r.write(CMD, &[5, 1, 2]),
        Err(ExceptionCode::IllegalDataValue)
    );
    assert_eq!(r.read(CMD, 3).unwrap(), vec![0, 0, 0]);
    assert_eq!(
        r.write(FLANGE_VALID, &[3]),
        Err(ExceptionCode::IllegalDataValue)
    );
}

#[test]
fn results_appear_whole_with_one_data_ready_step_in_either_word_order() {
    for order in [WordOrder::HighFirst, WordOrder::LowFirst] {
        let mut r = idle(2, order);
        let cmd = r.write(CMD, &[1]).unwrap().unwrap();
        r.begin(&cmd).unwrap();
        assert_eq!(at(&r, ACK), 1, "taken");
        let ready = at(&r, DATA_READY);
        let slot = Slot {
            pose: [100.5, -200.25, 3.0, 10.0, 20.0, 30.0, 0.0],
            score: 0.875,
            part: 2,
            grasp: 1,
            ..Slot::default()
        };
        r.finish(
            1,
            &Published {
                seq: Some(70_000),
                status: Some(Status::Ok),
                reason: None,
                base_frame: true,
                slots: vec![slot, slot, slot],
            },
        );
        assert_eq!(at(&r, DATA_READY), ready.wrapping_add(1));
        assert_eq!(at(&r, STATE), State::Idle as u16);
        let w = r.read(SEQ, 2).unwrap();
        assert_eq!(order.join([w[0], w[1]]), 70_000);
        assert_eq!(at(&r, STATUS), Status::Ok as u16);
        assert_eq!(at(&r, COUNT), 2, "clipped to the slots");
        assert_eq!(at(&r, RESULT_CMD), 1);
        assert_eq!(at(&r, FRAME), 1);
        assert_eq!(at(&r, ORIGIN), Origin::Daemon as u16);
        for k in 0..2 {
            let b = SLOTS + k * SLOT_LEN;
            for (i, v) in slot.pose.iter().enumerate() {
                assert_eq!(f32_at(&r, b + 2 * i as u16, order), *v);
            }
            assert_eq!(f32_at(&r, b + SLOT_SCORE, order), 0.875);
            assert_eq!(at(&r, b + SLOT_PART), 2);
            assert_eq!(at(&r, b + SLOT_GRASP), 1);
        }
        // The high word of 100.5f32 is 0x42C9.
        let raw = r.read(SLOTS, 2).unwrap();
        let want = if order == WordOrder::HighFirst { 0 } else { 1 };
        assert_eq!(raw[want], 0x42C9);
    }
}

#[test]
fn busy_and_fault_answer_at_once_and_every_command_gets_one_result() {
    let mut r = Registers::new(1, WordOrder::HighFirst);
    assert_eq!(at(&r, STATE), State::Fault as u16);
    assert_eq!(at(&r, FAULT), Fault::DaemonUnreachable as u16);
    let c1 = r.write(CMD, &[1]).unwrap().unwrap();
    assert_eq!(r.begin(&c1), Err(Reason::DaemonUnreachable));
    assert_eq!((at(&r, ACK), at(&r, RESULT_CMD)), (1, 1));
    let w = r.read(SEQ, 2).unwrap();
    assert_eq!(
        WordOrder::HighFirst.join([w[0], w[1]]),
        BRIDGE_SEQ,
        "a bridge-made answer is not seq 0"
    );
    assert_eq!(at(&r, ORIGIN), Origin::Bridge as u16);
    assert_eq!(at(&r, STATUS), Status::Failed as u16);
    assert_eq!(at(&r, REASON), Reason::DaemonUnreachable as u16);
    assert_eq!(at(&r, DATA_READY), 1);
    r.set_fault(Fault::None);
    let c2 = r.write(CMD, &[2]).unwrap().unwrap();
    r.begin(&c2).unwrap();
    let c3 = r.write(CMD, &[3]).unwrap().unwrap();
    assert_eq!(r.begin(&c3), Err(Reason::Busy));
    assert_eq!(at(&r, ACK), 3, "taken at once");
    assert_eq!(
        (at(&r, RESULT_CMD), at(&r, DATA_READY)),
        (1, 1),
        "busy waits for the running command's answer"
    );
    // A fault while busy keeps busy until the result, then shows the fault.
    r.set_fault(Fault::DaemonFault);
    assert_eq!(r.state(), State::Busy);
    r.finish(2, &failed(Reason::PipelineDown));
    assert_eq!(r.state(), State::Fault);
    assert_eq!(at(&r, FAULT), Fault::DaemonFault as u16);
    assert_eq!(at(&r, DATA_READY), 3, "2's answer, then 3's busy");
    assert_eq!(at(&r, ACK), 3, "never back to 2");
    assert_eq!(
        (at(&r, RESULT_CMD), at(&r, REASON)),
        (2, Reason::PipelineDown as u16),
        "the block keeps the measured command"
    );
    assert_eq!(
        log(&r, 0)[..2],
        [3, 3],
        "3's busy answer is the newest in the log"
    );
    assert_eq!(log(&r, 0)[5], Reason::Busy as u16);
    // Published but the daemon still signals: data-ready moves, the state stays busy.
    r.set_fault(Fault::None);
    let c4 = r.write(CMD, &[4]).unwrap().unwrap();
    r.begin(&c4).unwrap();
    r.publish(4, &failed(Reason::NotFound));
    assert_eq!((at(&r, DATA_READY), at(&r, RESULT_CMD)), (4, 4));
    assert_eq!(r.state(), State::Busy);
    r.release();
    assert_eq!(r.state(), State::Idle);
    let h = at(&r, HEARTBEAT);
    r.beat();
    assert_eq!(at(&r, HEARTBEAT), h.wrapping_add(1));
}

/// Takes command `counter` and answers it with the daemon's result `seq` and `slots`.
fn measure(r: &mut Registers, counter: u16, seq: u32, slots: Vec<Slot>) {
    let cmd = r.write(CMD, &[counter]).unwrap().unwrap();
    r.begin(&cmd).unwrap();
    r.finish(
        counter,
        &Published {
            seq: Some(seq),
            status: Some(Status::Ok),
            slots,
            ..Published::default()
        },
    );
}

#[test]
fn picks_land_in_each_slots_flags_and_visible_registers_in_the_daemons_order() {
    for order in [WordOrder::HighFirst, WordOrder::LowFirst] {
        let mut r = idle(4, order);
        let at_pose = |x: f32| [x, 2.0, 600.0, 10.0, 20.0, 30.0, 0.0];
        // The daemon's order: not pickable, pickable, pickable (the PLC takes slot 1).
        let picks = [(false, 0.71f32), (true, 0.96), (true, 0.8004)];
        let slots: Vec<Slot> = picks
            .iter()
            .enumerate()
            .map(|(k, &(pickable, visible))| Slot {
                pose: at_pose(k as f32),
                score: 0.9,
                part: 1,
                grasp: 0,
                pickable,
                visible,
            })
            .collect();
        measure(&mut r, 1, 3, slots.clone());
        assert_eq!(at(&r, COUNT), 3);
        let want = [(0, 710), (1, 960), (1, 800), (0, 0)];
        for (k, (flags, per_mille)) in want.into_iter().enumerate() {
            let b = SLOTS + k as u16 * SLOT_LEN;
            let w = r.read(b, SLOT_LEN).unwrap();
            assert_eq!((w[18], w[19]), (flags, per_mille), "slot {k}");
            assert_eq!(at(&r, b + SLOT_FLAGS) & FLAG_PICKABLE, flags, "slot {k}");
            assert_eq!(at(&r, b + SLOT_VISIBLE), per_mille, "slot {k}");
            if k < 3 {
                // The slot's order is the daemon's: its x says which instance it is.
                assert_eq!(f32_at(&r, b, order), k as f32, "slot {k}");
            }
        }
        // The PLC's rule: the first slot with bit 0 set.
        let flags_of = |k: u16| at(&r, SLOTS + k * SLOT_LEN + SLOT_FLAGS);
        let first = (0..at(&r, COUNT)).find(|&k| flags_of(k) & 1 == 1);
        assert_eq!(first, Some(1));

        // The picks change nothing else of a slot: the same instance without them reads
        // the same 18 registers, and 0 in +18 and +19.
        let mut plain = idle(4, order);
        let bare: Vec<Slot> = slots
            .iter()
            .map(|s| Slot {
                pickable: false,
                visible: 0.0,
                ..*s
            })
            .collect();
        measure(&mut plain, 1, 3, bare);
        for k in 0..4 {
            let b = SLOTS + k * SLOT_LEN;
            let (a, p) = (
                r.read(b, SLOT_LEN).unwrap(),
                plain.read(b, SLOT_LEN).unwrap(),
            );
            assert_eq!(a[..18], p[..18], "slot {k}");
            assert_eq!(p[18..], [0, 0], "slot {k}");
        }
        assert_eq!(r.read(ACK, SLOTS - ACK), plain.read(ACK, SLOTS - ACK));

        // The next result with fewer instances clears the slots it no longer uses.
        measure(&mut r, 2, 4, vec![slots[2]]);
        let w = r.read(SLOTS, 2 * SLOT_LEN).unwrap();
        assert_eq!((w[18], w[19]), (1, 800));
        assert!(w[20..].iter().all(|v| *v == 0), "{w:?}");
    }
}

#[test]
fn the_visible_share_is_rounded_per_mille_within_0_to_1000() {
    for (visible, want) in [
        (0.0f32, 0),
        (0.0004, 0),
        (0.0006, 1),
        (0.5, 500),
        (0.9996, 1000),
        (1.0, 1000),
        (1.2, 1000),
        (-0.1, 0),
        (f32::NAN, 0),
    ] {
        let s = Slot {
            visible,
            ..Slot::default()
        };
        assert_eq!(s.visible_per_mille(), want, "{visible}");
    }
    let flags = |pickable| {
        Slot {
            pickable,
            ..Slot::default()
        }
        .flags()
    };
    assert_eq!((flags(false), flags(true)), (0, FLAG_PICKABLE));
    assert_eq!(FLAG_PICKABLE, 1, "bit 0 (docs/modbus.md)");
    assert_eq!((SLOT_FLAGS, SLOT_VISIBLE, SLOT_LEN), (18, 19, 20));
}

/// Answer log entry `k` (0: newest).
fn log(r: &Registers, k: u16) -> Vec<u16> {
    r.read(LOG + k * LOG_ENTRY, LOG_ENTRY).unwrap()
}

#[test]
fn overlapping_commands_are_answered_in_order_and_the_measured_poses_stay() {
    let order = WordOrder::HighFirst;
    let mut r = idle(1, order);
    let slot = Slot {
        pose: [1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 0.0],
        score: 0.9,
        part: 1,
        grasp: 0,
        ..Slot::default()
    };
    let ok = Published {
        seq: Some(0),
        status: Some(Status::Ok),
        slots: vec![slot],
        ..Published::default()
    };
    let c = r.write(CMD, &[209]).unwrap().unwrap();
    r.begin(&c).unwrap();
    let mut acks = vec![at(&r, ACK)];
    for n in [210, 211] {
        let c = r.write(CMD, &[n]).unwrap().unwrap();
        assert_eq!(r.begin(&c), Err(Reason::Busy));
        acks.push(at(&r, ACK));
    }
    assert_eq!(
        at(&r, DATA_READY),
        0,
        "nothing published before 209's answer"
    );
    r.publish(209, &ok);
    acks.push(at(&r, ACK));
    assert_eq!(
        acks,
        [209, 210, 211, 211],
        "the acknowledge counter never goes back"
    );
    assert_eq!(at(&r, DATA_READY), 3, "one step per answer");
    // The block: 209's result, seq 0 from the daemon (origin 1), its pose.
    let w = r.read(SEQ, 2).unwrap();
    assert_eq!(order.join([w[0], w[1]]), 0);
    assert_eq!(
        (at(&r, RESULT_CMD), at(&r, STATUS), at(&r, ORIGIN)),
        (209, Status::Ok as u16, Origin::Daemon as u16)
    );
    assert_eq!(f32_at(&r, SLOTS, order), 1.0);
    // The log, newest first: 211 busy, 210 busy, 209 ok, each with its data-ready step.
    let max = order.split(BRIDGE_SEQ);
    let busy = |cmd, ready| {
        vec![
            cmd,
            ready,
            max[0],
            max[1],
            Status::Failed as u16,
            Reason::Busy as u16,
            0,
            2,
        ]
    };
    assert_eq!(log(&r, 0), busy(211, 3));
    assert_eq!(log(&r, 1), busy(210, 2));
    assert_eq!(log(&r, 2), [209, 1, 0, 0, Status::Ok as u16, 0, 1, 1]);
    assert_eq!(log(&r, 3), [0; 8], "empty entries read 0");
    // While the daemon still signals 209, a command is answered busy at once (log only).
    let c = r.write(CMD, &[212]).unwrap().unwrap();
    assert_eq!(r.begin(&c), Err(Reason::Busy));
    assert_eq!((at(&r, ACK), at(&r, DATA_READY)), (212, 4));
    assert_eq!(log(&r, 0)[0], 212);
    assert_eq!(at(&r, RESULT_CMD), 209);
    r.release();
    // The status page's list: every answer, bridge-made ones marked.
    let origins: Vec<(u16, Origin)> = r.answers().map(|a| (a.counter, a.origin())).collect();
    assert_eq!(
        origins,
        [
            (209, Origin::Daemon),
            (210, Origin::Bridge),
            (211, Origin::Bridge),
            (212, Origin::Bridge)
        ]
    );
    // The log is a block of its own: reads within it, not across.
    assert!(r.read(LOG, LOG_LEN * LOG_ENTRY).is_ok());
    assert_eq!(
        r.read(LOG_END - 1, 2),
        Err(ExceptionCode::IllegalDataAddress)
    );
    assert_eq!(r.read(LOG - 1, 2), Err(ExceptionCode::IllegalDataAddress));
}

#[test]
fn every_daemon_failure_reason_has_its_own_register_code() {
    use dcspose_protocol::Failure;
    let mut codes = Vec::new();
    for f in Failure::ALL {
        let name = serde_json::to_value(f).unwrap();
        let r = Reason::from_daemon(name.as_str().unwrap());
        assert_ne!(
            r,
            Reason::Other,
            "daemon reason {name} has no register code"
        );
        codes.push(r as u16);
    }
    codes.sort_unstable();
    codes.dedup();
    assert_eq!(
        codes.len(),
        Failure::ALL.len(),
        "two reasons share a code: {codes:?}"
    );
    assert_eq!(Reason::from_daemon("empty") as u16, 17);
}
