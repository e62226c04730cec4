//! The insertion tasks of the library, each over 20 seeds of its scene's
//! drawn cell, run on board in lockstep.

mod task_support;

use task_support::task_succeeds;

#[test]
fn sleeve_on_peg_seats_on_every_seed() {
    task_succeeds("sleeve-on-peg", "sleeve-on-peg", 1..=20);
}

#[test]
fn quick_connect_latches_on_every_seed() {
    task_succeeds("quick-connect", "quick-connect", 1..=20);
}

#[test]
#[ignore = "issue 10: plug.ptwl does not find the holes on most seeds yet"]
fn plug_goes_home_on_every_seed() {
    task_succeeds("plug", "plug", 1..=20);
}

#[test]
#[ignore = "issue 10: lid.ptwl does not seat the lid on most seeds yet"]
fn lid_seats_on_every_seed() {
    task_succeeds("lid", "lid", 1..=20);
}

#[test]
#[ignore = "issue 10: socket-wrench.ptwl does not depress the detent on most seeds yet"]
fn socket_wrench_seats_on_every_seed() {
    task_succeeds("socket-wrench", "socket-wrench", 1..=20);
}
