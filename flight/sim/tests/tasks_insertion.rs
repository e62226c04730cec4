//! The insertion tasks of the library, each over 20 seeds of its scene's
//! drawn cell, run on board in lockstep.

mod task_support;

use task_support::task_succeeds;

#[test]
fn sleeve_on_peg_seats_on_every_seed() {
    task_succeeds("sleeve-on-peg", "sleeve-on-peg", 1..=20);
}
