//! The real-time cycle's ordering against the sans-IO [`FramePacer`] in virtual time: the cycle
//! runs on its sensor frame's arrival, the reads sit just before the next frame and are over
//! before it comes, a silent stream falls back to timeouts, an overrun skips slots and never
//! bursts. No links, no clock: the test hands the pacer the arrival times.
#![allow(clippy::unwrap_used, clippy::expect_used)]

use std::time::Duration;

use landing_gear::cycle::{FramePacer, READ_GUARD, TIMER_SLACK};

const PERIOD: Duration = Duration::from_millis(5);
/// Four frames per cycle: the board streams at 800 Hz.
const STREAM: Duration = Duration::from_micros(1250);
/// Board time runs this far ahead of host time.
const BOARD_OFFSET_US: u64 = 7_000_000;
/// Eight reads at Return Delay 0, 1 Mbps, with a pty's scheduling.
const READS: Duration = Duration::from_micros(1_700);
/// The same by the bus timing model.
const MODELLED: Duration = Duration::from_micros(1_280);

fn us(d: Duration) -> u64 {
    d.as_micros() as u64
}

/// Host arrival of frame `k` stamped `board_us`: a transit of 80 us plus up to 0.9 ms of
/// jitter (the simulator emits frames on its 1 ms passes).
fn arrival(board_us: u64, k: u64) -> Duration {
    let jitter = (k * 7919) % 900;
    Duration::from_micros(board_us - BOARD_OFFSET_US + 80 + jitter)
}

/// A pacer whose first frame, stamped [`BOARD_OFFSET_US`], came at `at` and started a cycle.
fn first_cycle_at(at: Duration) -> FramePacer {
    let mut pacer = FramePacer::new(PERIOD, STREAM);
    pacer.handle_frame(at, BOARD_OFFSET_US);
    pacer.handle_cycle_start(at);
    pacer
}

/// Feeds frame `k` of a stream whose first frame is stamped `first_us`; true when the cycle is
/// due on it.
fn feed(pacer: &mut FramePacer, first_us: u64, k: u64) -> (Duration, bool) {
    let board_us = first_us + k * us(STREAM);
    let at = arrival(board_us, k);
    pacer.handle_frame(at, board_us);
    (at, pacer.poll_timeout().is_none())
}

#[test]
fn the_cycle_runs_on_every_fourth_frame_at_its_arrival() {
    let mut pacer = FramePacer::new(PERIOD, STREAM);
    let first = BOARD_OFFSET_US + 20_000;
    let mut cycles = Vec::new();
    for k in 0..400u64 {
        let (at, due) = feed(&mut pacer, first, k);
        assert_eq!(due, k % 4 == 0, "frame {k}");
        if due {
            assert_eq!(
                pacer.handle_cycle_start(at),
                0,
                "frame {k}: nothing passed over"
            );
            cycles.push(at);
            // The cycle's work takes 2 ms: nothing is skipped.
            assert_eq!(pacer.handle_idle(at + Duration::from_millis(2)), 0);
            // Until the next slot's frame, the cycle waits; its timeout lies beyond that frame.
            let timeout = pacer.poll_timeout().expect("waiting");
            let next_board = first + (k + 4) * us(STREAM);
            assert!(timeout > arrival(next_board, k + 4), "frame {k}");
        }
    }
    assert_eq!(cycles.len(), 100);
}

/// The reads of a cycle are over [`READ_GUARD`] before the earliest the next frame can come,
/// and start as late as that allows: the positions the next cycle's controller sees are at most
/// guard + timer slack + the reads' duration (+ the frame's jitter) old when its frame arrives.
#[test]
fn the_reads_sit_just_before_the_next_frame_and_end_before_it() {
    let mut pacer = FramePacer::new(PERIOD, STREAM);
    let first = BOARD_OFFSET_US + 20_000;
    let mut last_reads: Option<(Duration, Duration)> = None;
    let mut checked = 0;
    for k in 0..800u64 {
        let (at, due) = feed(&mut pacer, first, k);
        if !due {
            continue;
        }
        pacer.handle_cycle_start(at);
        if let Some((start, end)) = last_reads {
            assert!(
                end <= at,
                "frame {k}: reads end {end:?} after the frame {at:?}"
            );
            // Once the pacer has seen enough transits: the oldest position read is fresh.
            if k > 100 {
                let age = at - start;
                assert!(
                    age <= READS + READ_GUARD + TIMER_SLACK + Duration::from_micros(900),
                    "frame {k}: the first position read is {age:?} old"
                );
                checked += 1;
            }
        }
        // The goals go out 50 us after the frame; the reads follow in their window.
        let goals_out = at + Duration::from_micros(50);
        let window = pacer.poll_reads(goals_out, MODELLED);
        let end = window.end.expect("a prediction after the first frame");
        let start = window.start;
        assert!(start >= goals_out);
        if k > 8 {
            assert!(
                start + READS <= end,
                "frame {k}: reads from {start:?} past {end:?}"
            );
        }
        pacer.handle_reads_done(READS);
        last_reads = Some((start, start + READS));
        assert_eq!(pacer.handle_idle(start + READS), 0);
    }
    assert!(checked > 150);
}

#[test]
fn without_frames_the_cycles_keep_the_grid_and_skip_what_passed() {
    let mut pacer = FramePacer::new(PERIOD, STREAM);
    for n in 1..=3u32 {
        let t = pacer.poll_timeout().expect("a timeout");
        assert_eq!(t, PERIOD * n);
        assert_eq!(pacer.handle_cycle_start(t), 0);
        // No prediction: the reads run at once.
        let w = pacer.poll_reads(t, MODELLED);
        assert_eq!((w.start, w.end), (t, None));
        assert_eq!(pacer.handle_idle(t + Duration::from_millis(1)), 0);
    }
    // A cycle that ends two and a half periods after its start skips the two ticks whose time
    // passed; the next one is on the grid.
    let t = pacer.poll_timeout().unwrap();
    assert_eq!(t, PERIOD * 4);
    pacer.handle_cycle_start(t);
    assert_eq!(pacer.handle_idle(t + PERIOD * 5 / 2), 2);
    assert_eq!(pacer.poll_timeout(), Some(PERIOD * 7));
}

#[test]
fn a_silent_stream_times_out_half_a_period_past_each_predicted_frame() {
    let mut pacer = FramePacer::new(PERIOD, STREAM);
    let slot = BOARD_OFFSET_US;
    let at = Duration::from_millis(100);
    pacer.handle_frame(at, slot);
    assert!(pacer.poll_timeout().is_none());
    pacer.handle_cycle_start(at);
    // The stream stops. The next frame was due one period later.
    for n in 1..=4u32 {
        let timeout = pacer.poll_timeout().expect("a timeout");
        assert_eq!(timeout, at + PERIOD * n + PERIOD / 2, "cycle {n}");
        assert_eq!(pacer.handle_cycle_start(timeout), 0);
        assert_eq!(pacer.handle_idle(timeout + Duration::from_millis(1)), 0);
    }
    // The stream is back on its slots.
    pacer.handle_frame(at + PERIOD * 5, slot + 5 * us(PERIOD));
    assert!(pacer.poll_timeout().is_none());
    assert_eq!(pacer.handle_cycle_start(at + PERIOD * 5), 0);
}

/// A cycle that overran: the slots whose frames came more than a quarter period before it
/// ended are skipped, and the next cycle waits for the next slot's frame (no burst, no cycle
/// on a stale frame); a cycle that ends right as a frame comes runs on that frame.
#[test]
fn an_overrun_skips_the_slots_that_passed_and_never_bursts() {
    let slot = BOARD_OFFSET_US;
    let t0 = Duration::from_millis(10);
    let mut pacer = first_cycle_at(t0);
    // The cycle runs 2.3 periods: frames of two more slots came meanwhile.
    for k in 1..=9u64 {
        pacer.handle_frame(t0 + STREAM * k as u32, slot + k * us(STREAM));
    }
    let end = t0 + PERIOD * 23 / 10;
    assert_eq!(pacer.handle_idle(end), 2, "the slots at 1 and 2 periods");
    let timeout = pacer
        .poll_timeout()
        .expect("waits for the third slot's frame");
    assert!(timeout > t0 + PERIOD * 3);
    pacer.handle_frame(t0 + PERIOD * 3, slot + 3 * us(PERIOD));
    assert!(pacer.poll_timeout().is_none());
    assert_eq!(pacer.handle_cycle_start(t0 + PERIOD * 3), 0);

    // A cycle of exactly three periods: the slot due at its end is still due.
    let t1 = t0 + PERIOD * 3;
    for k in 13..=24u64 {
        pacer.handle_frame(t0 + STREAM * k as u32, slot + k * us(STREAM));
    }
    assert_eq!(pacer.handle_idle(t1 + PERIOD * 3), 2);
    assert!(pacer.poll_timeout().is_none(), "its frame is in: run now");
    assert_eq!(pacer.handle_cycle_start(t1 + PERIOD * 3), 0);
}

#[test]
fn frames_of_several_slots_at_once_run_one_cycle_on_the_newest() {
    let slot = BOARD_OFFSET_US;
    let mut pacer = first_cycle_at(Duration::from_millis(1));
    pacer.handle_idle(Duration::from_millis(2));
    // A stalled link delivers two slots' frames in one read, in time for the second.
    let at = Duration::from_millis(11);
    for k in 1..=8u64 {
        pacer.handle_frame(at, slot + k * us(STREAM));
    }
    assert!(pacer.poll_timeout().is_none());
    assert_eq!(
        pacer.handle_cycle_start(at),
        1,
        "the first slot is passed over"
    );
    assert!(
        pacer.poll_timeout().is_some(),
        "the next slot is one period on"
    );
}

#[test]
fn a_lost_slot_frame_lets_the_next_frame_start_the_cycle() {
    let slot = BOARD_OFFSET_US;
    let ms = Duration::from_millis;
    let mut pacer = first_cycle_at(ms(1));
    for k in 1..4u64 {
        pacer.handle_frame(ms(1) + STREAM * k as u32, slot + k * us(STREAM));
        assert!(pacer.poll_timeout().is_some());
    }
    pacer.handle_idle(ms(4));
    // Frame 4 (the slot's) is lost; frame 5 is the cycle's, nothing skipped.
    pacer.handle_frame(ms(1) + STREAM * 5, slot + 5 * us(STREAM));
    assert!(pacer.poll_timeout().is_none());
    assert_eq!(pacer.handle_cycle_start(ms(1) + STREAM * 5), 0);
    // The slots stay on the board's grid: frame 8 is the next cycle's.
    for k in 6..8u64 {
        pacer.handle_frame(ms(1) + STREAM * k as u32, slot + k * us(STREAM));
        assert!(pacer.poll_timeout().is_some(), "frame {k}");
    }
    pacer.handle_frame(ms(1) + STREAM * 8, slot + 8 * us(STREAM));
    assert!(pacer.poll_timeout().is_none());
}

#[test]
fn a_board_whose_clock_went_back_is_followed_on_its_new_clock() {
    let mut pacer = FramePacer::new(PERIOD, STREAM);
    let ms = Duration::from_millis;
    pacer.handle_frame(ms(1), 50_000_000);
    pacer.handle_cycle_start(ms(1));
    pacer.handle_idle(ms(2));
    // The board restarted: its clock begins again near zero.
    pacer.handle_frame(ms(6), 1_000);
    assert!(pacer.poll_timeout().is_none());
    assert_eq!(pacer.handle_cycle_start(ms(6)), 0);
    assert_eq!(pacer.handle_idle(ms(7)), 0);
    pacer.handle_frame(ms(7), 1_000 + us(STREAM));
    assert!(pacer.poll_timeout().is_some());
    pacer.handle_frame(ms(11), 1_000 + us(PERIOD));
    assert!(pacer.poll_timeout().is_none());
}
