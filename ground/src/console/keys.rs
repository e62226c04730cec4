//! The key map: every binding, the context it works in and its help text,
//! in one table.
//!
//! The hint bar at the bottom of the screen and the `?` overlay are both
//! generated from [`BINDINGS`], so what the screen says a key does is what
//! it does (gitui's rule). Contexts are checked most specific first; the
//! global bindings apply wherever no text is being typed.

use ratatui::crossterm::event::{KeyCode, KeyEvent, KeyModifiers};

/// Where the keyboard focus is, which decides what a key means.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Context {
    /// Anywhere no text is being typed.
    Global,
    /// A form tab (PTWL, RWE, Dither), browsing its fields.
    Form,
    /// The Queue tab.
    Queue,
    /// The Log tab.
    Log,
    /// Typing into a form field.
    Edit,
    /// Typing on the `:` command line.
    Command,
    /// A yes/no question is open.
    Confirm,
    /// The `?` overlay is open.
    Overlay,
    /// The gain-profile picker is open.
    Picker,
}

impl Context {
    /// Heading in the help overlay.
    pub fn title(self) -> &'static str {
        match self {
            Context::Global => "Everywhere (not typing)",
            Context::Form => "PTWL / RWE / Dither forms",
            Context::Queue => "Queue",
            Context::Log => "Log",
            Context::Edit => "Editing a field",
            Context::Command => "Command line",
            Context::Confirm => "Confirmation",
            Context::Overlay => "Help overlay",
            Context::Picker => "Gain-profile picker",
        }
    }

    /// True where typed characters are text, so global keys do not apply.
    pub fn takes_text(self) -> bool {
        matches!(self, Context::Edit | Context::Command)
    }

    /// True for the contexts of the three tabs that browse (global keys
    /// apply there too).
    pub fn browses(self) -> bool {
        matches!(
            self,
            Context::Global | Context::Form | Context::Queue | Context::Log
        )
    }
}

/// A key as the map names it.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Key {
    /// A printable character (upper case when typed with shift).
    Char(char),
    /// Control plus a letter.
    Ctrl(char),
    /// Any other key.
    Code(KeyCode),
}

impl Key {
    /// The map's name for a terminal key event.
    pub fn of(ev: &KeyEvent) -> Key {
        match ev.code {
            KeyCode::Char(c) if ev.modifiers.contains(KeyModifiers::CONTROL) => {
                Key::Ctrl(c.to_ascii_lowercase())
            }
            KeyCode::Char(c) => Key::Char(c),
            code => Key::Code(code),
        }
    }
}

/// What a key does.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Action {
    /// Leave the console.
    Quit,
    /// Open or close the `?` overlay.
    Help,
    /// Show tab `n` (0-based).
    Tab(usize),
    /// The next tab.
    NextTab,
    /// The previous tab.
    PrevTab,
    /// Open the `:` command line.
    OpenCommand,
    /// Acknowledge the latched alarm.
    Ack,
    /// Hold or release the ground queue.
    ToggleHold,
    /// Abort all (asks first).
    Abort,
    /// Freeze the attractor (urgent).
    Freeze,
    /// Ask flight for command authority, taking it over if another holds it.
    TakeAuthority,
    /// Give command authority up.
    ReleaseAuthority,
    /// Switch the emulated link to the next preset.
    NextLink,
    /// Start or end an emulated blackout.
    Blackout,
    /// Change the wrench charts' time window.
    ChartWindow,
    /// Open the gain-profile picker.
    PickProfile,
    /// Select the field or row above.
    Up,
    /// Select the field or row below.
    Down,
    /// Edit the selected field.
    Edit,
    /// The previous choice of a choice field.
    Left,
    /// The next choice of a choice field.
    Right,
    /// Toggle a toggle field.
    Toggle,
    /// Send the form's command.
    Send,
    /// Put the form back to its defaults.
    Reset,
    /// Delete the selected unsent command.
    Delete,
    /// Move the selected unsent command earlier.
    MoveUp,
    /// Move the selected unsent command later.
    MoveDown,
    /// Copy the selected command to the command line to edit and re-send.
    Recall,
    /// Scroll a page up.
    PageUp,
    /// Scroll a page down.
    PageDown,
    /// Follow the newest lines.
    Follow,
    /// Accept the typed text.
    Accept,
    /// Accept and edit the next field.
    AcceptNext,
    /// Accept and edit the previous field.
    AcceptPrev,
    /// Throw the typed text away.
    Cancel,
    /// Complete the word at the cursor.
    Complete,
    /// An older command from the history.
    HistoryPrev,
    /// A newer command from the history.
    HistoryNext,
    /// Clear the line.
    Clear,
    /// Answer yes.
    Yes,
    /// Answer no.
    No,
}

/// One binding.
#[derive(Clone, Copy, Debug)]
pub struct Binding {
    /// Where it works.
    pub context: Context,
    /// The keys that trigger it.
    pub keys: &'static [Key],
    /// How the keys are written on screen.
    pub shown: &'static str,
    /// What it does.
    pub action: Action,
    /// Short label for the hint bar.
    pub hint: &'static str,
    /// Sentence for the help overlay.
    pub help: &'static str,
    /// Shown on the hint bar.
    pub on_bar: bool,
}

const fn b(
    context: Context,
    keys: &'static [Key],
    shown: &'static str,
    action: Action,
    hint: &'static str,
    help: &'static str,
    on_bar: bool,
) -> Binding {
    Binding {
        context,
        keys,
        shown,
        action,
        hint,
        help,
        on_bar,
    }
}

use Context as C;
use Key::{Char as Ch, Code as K, Ctrl};

/// Every binding of the console, most specific context first within each
/// group; the hint bar shows them in this order.
#[rustfmt::skip]
pub const BINDINGS: &[Binding] = &[
    // Confirmation
    b(C::Confirm, &[Ch('y'), Ch('Y'), K(KeyCode::Enter)], "y", Action::Yes, "yes", "Answer yes: go ahead.", true),
    b(C::Confirm, &[Ch('n'), Ch('N'), K(KeyCode::Esc)], "n/Esc", Action::No, "no", "Answer no: nothing is sent.", true),
    // Overlay
    b(C::Overlay, &[Ch('?'), K(KeyCode::Esc), Ch('q')], "?/Esc", Action::Help, "close help", "Close this overlay.", true),
    // Picker
    b(C::Picker, &[K(KeyCode::Up), Ch('k')], "↑/k", Action::Up, "up", "The profile above.", true),
    b(C::Picker, &[K(KeyCode::Down), Ch('j')], "↓/j", Action::Down, "down", "The profile below.", true),
    b(C::Picker, &[K(KeyCode::Enter)], "Enter", Action::Accept, "select", "Send `profile NAME`: flight switches gains bumplessly.", true),
    b(C::Picker, &[K(KeyCode::Esc), Ch('p')], "Esc", Action::Cancel, "close", "Close the picker; nothing is sent.", true),
    // Editing a field
    b(C::Edit, &[K(KeyCode::Enter)], "Enter", Action::Accept, "accept", "Keep the typed value.", true),
    b(C::Edit, &[K(KeyCode::Tab)], "Tab", Action::AcceptNext, "next field", "Keep it and edit the next field.", true),
    b(C::Edit, &[K(KeyCode::BackTab)], "S-Tab", Action::AcceptPrev, "prev field", "Keep it and edit the previous field.", false),
    b(C::Edit, &[K(KeyCode::Esc)], "Esc", Action::Cancel, "cancel", "Put the value back as it was.", true),
    b(C::Edit, &[Ctrl('u')], "C-u", Action::Clear, "clear", "Empty the field (blank means the default).", true),
    // Command line
    b(C::Command, &[K(KeyCode::Enter)], "Enter", Action::Accept, "send", "Parse the line; when valid, send it (or ask first when critical). A mistake is shown at its column and nothing is sent.", true),
    b(C::Command, &[K(KeyCode::Tab)], "Tab", Action::Complete, "complete", "Complete the keyword, key, profile or preset at the cursor; again for the next candidate.", true),
    b(C::Command, &[K(KeyCode::Up)], "↑", Action::HistoryPrev, "history", "Older lines from this run's history.", true),
    b(C::Command, &[K(KeyCode::Down)], "↓", Action::HistoryNext, "newer", "Newer lines from the history.", false),
    b(C::Command, &[Ctrl('u')], "C-u", Action::Clear, "clear", "Clear the line.", false),
    b(C::Command, &[K(KeyCode::Esc)], "Esc", Action::Cancel, "close", "Close the command line; nothing is sent.", true),
    // Forms
    b(C::Form, &[K(KeyCode::Up), Ch('k')], "↑↓", Action::Up, "field", "Select a field (↑/↓ or k/j).", true),
    b(C::Form, &[K(KeyCode::Down), Ch('j')], "↓/j", Action::Down, "down", "The next field.", false),
    b(C::Form, &[K(KeyCode::Enter), Ch('e')], "Enter", Action::Edit, "edit", "Edit the selected field (typing replaces it; Tab goes on to the next).", true),
    b(C::Form, &[K(KeyCode::Left)], "←→", Action::Left, "choose", "Change a choice (frame, profile, preset, axis).", true),
    b(C::Form, &[K(KeyCode::Right)], "→", Action::Right, "next choice", "The next choice.", false),
    b(C::Form, &[Ch(' ')], "Space", Action::Toggle, "toggle", "Toggle an axis of the RWE mask.", false),
    b(C::Form, &[Ch('s')], "s", Action::Send, "send", "Send the form's command (it is checked first; critical ones ask).", true),
    b(C::Form, &[Ch('c')], "c", Action::Reset, "reset", "Put the form back to its defaults.", false),
    // Queue
    b(C::Queue, &[K(KeyCode::Up), Ch('k')], "↑↓", Action::Up, "select", "Select a command (↑/↓ or k/j).", true),
    b(C::Queue, &[K(KeyCode::Down), Ch('j')], "↓/j", Action::Down, "down", "The command below.", false),
    b(C::Queue, &[Ch('d'), K(KeyCode::Delete)], "d", Action::Delete, "delete", "Delete the selected command if it has not left ground.", true),
    b(C::Queue, &[Ch('K')], "K/J", Action::MoveUp, "move", "Move the selected unsent command up (K) or down (J); the queue must be held.", true),
    b(C::Queue, &[Ch('J')], "J", Action::MoveDown, "move down", "Move the selected unsent command down.", false),
    b(C::Queue, &[Ch('e'), K(KeyCode::Enter)], "e", Action::Recall, "edit/resend", "Copy the selected command to the command line, to edit and send again.", true),
    // Log
    b(C::Log, &[K(KeyCode::Up), Ch('k')], "↑↓", Action::Up, "scroll", "Scroll the log (↑/↓, PgUp/PgDn).", true),
    b(C::Log, &[K(KeyCode::Down), Ch('j')], "↓/j", Action::Down, "down", "Scroll down.", false),
    b(C::Log, &[K(KeyCode::PageUp)], "PgUp", Action::PageUp, "page up", "A page up.", false),
    b(C::Log, &[K(KeyCode::PageDown)], "PgDn", Action::PageDown, "page down", "A page down.", false),
    b(C::Log, &[Ch('G'), K(KeyCode::End)], "G", Action::Follow, "follow", "Follow the newest lines.", true),
    // Everywhere
    b(C::Global, &[Ch(':')], ":", Action::OpenCommand, "command", "Open the command line (ptwl, rwe, dither, profile, enable, hold, freeze, abort, tare, clear-safety; `robot NAME [key=FILE]` switches robots).", true),
    b(C::Global, &[Ch('1'), Ch('2'), Ch('3'), Ch('4'), Ch('5'), Ch('6')], "1-6", Action::Tab(0), "tabs", "Show a tab: 1 PTWL, 2 RWE, 3 Dither, 4 Queue, 5 Log, 6 Help.", true),
    b(C::Global, &[K(KeyCode::Tab)], "Tab", Action::NextTab, "next tab", "The next tab (Shift-Tab the previous).", false),
    b(C::Global, &[K(KeyCode::BackTab)], "S-Tab", Action::PrevTab, "prev tab", "The previous tab.", false),
    b(C::Global, &[Ch('a')], "a", Action::Ack, "ack", "Acknowledge the latched red alarm.", true),
    b(C::Global, &[Ch('h')], "h", Action::ToggleHold, "hold/release", "Hold the ground queue (nothing more is sent) or release it.", true),
    b(C::Global, &[Ch('!')], "!", Action::Abort, "abort all", "Abort all: the running behaviour and flight's queue, and ground's unsent commands (asks first).", true),
    b(C::Global, &[Ch('z')], "z", Action::Freeze, "freeze", "Freeze the attractor where it is (urgent, skips the queues).", false),
    b(C::Global, &[Ch('p')], "p", Action::PickProfile, "profile", "Choose the active gain profile (stiffness, damping, thresholds).", true),
    b(C::Global, &[Ch('T')], "T", Action::TakeAuthority, "take authority", "Ask flight for command authority; taking it from another console asks first.", false),
    b(C::Global, &[Ch('R')], "R", Action::ReleaseAuthority, "release authority", "Give command authority up (this console becomes read-only).", false),
    b(C::Global, &[Ch('L')], "L", Action::NextLink, "link preset", "Switch the emulated link to the next preset (lan → lab-2s → leo → geo → lunar → stress), when emulating.", false),
    b(C::Global, &[Ch('B')], "B", Action::Blackout, "blackout", "Start or end an emulated blackout, when emulating.", false),
    b(C::Global, &[Ch('w')], "w", Action::ChartWindow, "chart window", "Change the wrench charts' window (10 s, 30 s, 60 s).", false),
    b(C::Global, &[Ch('?')], "?", Action::Help, "help", "Open the help overlay with every key.", true),
    b(C::Global, &[Ch('q'), Ctrl('c')], "q", Action::Quit, "quit", "Leave the console (flight keeps running what it has).", true),
];

/// The action `key` triggers in `context`: the context's own binding, or a
/// global one where global keys apply.
pub fn lookup(context: Context, key: Key) -> Option<Action> {
    let find = |ctx: Context| {
        BINDINGS
            .iter()
            .find(|b| b.context == ctx && b.keys.contains(&key))
            .map(|b| match b.action {
                Action::Tab(_) => match key {
                    Key::Char(c @ '1'..='9') => Action::Tab(c as usize - '1' as usize),
                    _ => Action::Tab(0),
                },
                a => a,
            })
    };
    find(context).or_else(|| {
        if context.browses() && context != Context::Global {
            find(Context::Global)
        } else {
            None
        }
    })
}

/// The bindings to show on the hint bar in `context`, its own first.
pub fn hints(context: Context) -> impl Iterator<Item = &'static Binding> {
    let global = context.browses() && context != Context::Global;
    BINDINGS
        .iter()
        .filter(move |b| b.on_bar && b.context == context)
        .chain(
            BINDINGS
                .iter()
                .filter(move |b| global && b.on_bar && b.context == Context::Global),
        )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn number_keys_pick_their_tab_and_form_keys_fall_back_to_global_ones() {
        assert_eq!(lookup(Context::Form, Key::Char('3')), Some(Action::Tab(2)));
        assert_eq!(lookup(Context::Form, Key::Char('s')), Some(Action::Send));
        assert_eq!(lookup(Context::Queue, Key::Char('s')), None);
        assert_eq!(lookup(Context::Queue, Key::Char('q')), Some(Action::Quit));
        assert_eq!(lookup(Context::Command, Key::Char('q')), None);
        assert_eq!(lookup(Context::Confirm, Key::Char('q')), None);
    }

    #[test]
    fn no_key_is_bound_twice_in_one_context() {
        for a in BINDINGS {
            for b in BINDINGS {
                if std::ptr::eq(a, b) || a.context != b.context {
                    continue;
                }
                for k in a.keys {
                    assert!(!b.keys.contains(k), "{k:?} twice in {:?}", a.context);
                }
            }
        }
    }
}
