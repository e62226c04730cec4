//! The `:` command line: one line of the script language, edited in place,
//! completed with Tab, recalled from a history.
//!
//! Completion offers what the parser would accept at the cursor: command
//! keywords first, then the keys of that command (`z=`, `force=` …), dither
//! preset names after `dither`, gain-profile names after `profile` and in
//! `profile=`, and the word values of `frame=`, `axis=`, `keep=`,
//! `limits=` and `progress=`. The key lists mirror the parser's (which
//! keeps its own private); a key offered here that the parser refused
//! would show as a parse error, never be sent.

use ptwl_common::language::{DITHER_KEYS, KEYWORDS, PTWL_KEYS, RWE_KEYS};

/// The most lines the history keeps.
const HISTORY_LEN: usize = 200;

/// An open completion: the candidates for the word that started at
/// `start`, and which one is on the line now.
#[derive(Clone, Debug, PartialEq)]
struct Completion {
    start: usize,
    candidates: Vec<String>,
    index: usize,
}

/// The command line's state.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct CommandLine {
    /// The text (characters, so the cursor is a character index).
    text: Vec<char>,
    /// Cursor position, in characters.
    cursor: usize,
    /// Lines entered, oldest first.
    history: Vec<String>,
    /// Position while browsing the history (`history.len()` = the new line).
    browsing: Option<usize>,
    /// The line being typed before browsing began.
    draft: String,
    completion: Option<Completion>,
    /// The error of the last Enter: column (1-based) and message.
    pub error: Option<(usize, String)>,
}

/// What completion knows about the configuration.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Vocabulary {
    /// Gain profile names.
    pub profiles: Vec<String>,
    /// Dither preset names.
    pub presets: Vec<String>,
}

impl CommandLine {
    /// The text.
    pub fn text(&self) -> String {
        self.text.iter().collect()
    }

    /// The cursor, in characters.
    pub fn cursor(&self) -> usize {
        self.cursor
    }

    /// The history, oldest first.
    pub fn history(&self) -> &[String] {
        &self.history
    }

    /// Replaces the text (cursor at the end).
    pub fn set(&mut self, text: &str) {
        self.text = text.chars().collect();
        self.cursor = self.text.len();
        self.completion = None;
        self.error = None;
    }

    /// Empties the line.
    pub fn clear(&mut self) {
        self.set("");
        self.browsing = None;
    }

    /// Types a character at the cursor.
    pub fn insert(&mut self, c: char) {
        self.text.insert(self.cursor, c);
        self.cursor += 1;
        self.completion = None;
        self.error = None;
    }

    /// Deletes the character before the cursor.
    pub fn backspace(&mut self) {
        if self.cursor > 0 {
            self.cursor -= 1;
            self.text.remove(self.cursor);
        }
        self.completion = None;
        self.error = None;
    }

    /// Deletes the character under the cursor.
    pub fn delete(&mut self) {
        if self.cursor < self.text.len() {
            self.text.remove(self.cursor);
        }
        self.completion = None;
    }

    /// Moves the cursor by `delta` characters.
    pub fn move_cursor(&mut self, delta: isize) {
        let to = (self.cursor as isize + delta).clamp(0, self.text.len() as isize);
        self.cursor = to as usize;
        self.completion = None;
    }

    /// Cursor to the start (`false`) or the end (`true`).
    pub fn home_end(&mut self, end: bool) {
        self.cursor = if end { self.text.len() } else { 0 };
        self.completion = None;
    }

    /// Records an entered line in the history (not twice in a row).
    pub fn remember(&mut self, line: &str) {
        let line = line.trim();
        if line.is_empty() || self.history.last().is_some_and(|l| l == line) {
            return;
        }
        self.history.push(line.to_owned());
        if self.history.len() > HISTORY_LEN {
            self.history.remove(0);
        }
        self.browsing = None;
    }

    /// An older (`back`) or newer line from the history.
    pub fn browse(&mut self, back: bool) {
        if self.history.is_empty() {
            return;
        }
        let n = self.history.len();
        let at = match (self.browsing, back) {
            (None, true) => {
                self.draft = self.text();
                n - 1
            }
            (None, false) => return,
            (Some(i), true) => i.saturating_sub(1),
            (Some(i), false) if i + 1 >= n => {
                self.browsing = None;
                let draft = std::mem::take(&mut self.draft);
                self.set(&draft);
                return;
            }
            (Some(i), false) => i + 1,
        };
        self.browsing = Some(at);
        let line = self.history[at].clone();
        self.set(&line);
    }

    /// Completes the word at the cursor; pressed again, the next candidate.
    /// Returns the candidates, for the screen to list.
    pub fn complete(&mut self, vocab: &Vocabulary) -> Vec<String> {
        if let Some(c) = &mut self.completion {
            c.index = (c.index + 1) % c.candidates.len();
            let (start, word) = (c.start, c.candidates[c.index].clone());
            let candidates = c.candidates.clone();
            self.replace_word(start, &word);
            return candidates;
        }
        let before: String = self.text[..self.cursor].iter().collect();
        let start = before
            .rfind(' ')
            .map_or(0, |i| before[..i].chars().count() + 1);
        let word: String = self.text[start..self.cursor].iter().collect();
        let words: Vec<&str> = before.split_whitespace().collect();
        let first_word = words.len() <= 1 && !before.ends_with(' ');
        let candidates = if first_word {
            filter(KEYWORDS.iter().map(|s| s.to_string()), &word)
        } else {
            let command = words.first().copied().unwrap_or("");
            candidates_for(command, words.len(), before.ends_with(' '), &word, vocab)
        };
        if candidates.is_empty() {
            return candidates;
        }
        self.replace_word(start, &candidates[0]);
        if candidates.len() > 1 {
            // Keep the line at the first; Tab again steps through the rest.
            self.completion = Some(Completion {
                start,
                candidates: candidates.clone(),
                index: 0,
            });
        }
        candidates
    }

    fn replace_word(&mut self, start: usize, word: &str) {
        let completion = self.completion.take();
        self.text.drain(start..self.cursor);
        for (i, c) in word.chars().enumerate() {
            self.text.insert(start + i, c);
        }
        self.cursor = start + word.chars().count();
        self.completion = completion;
    }
}

fn filter(options: impl Iterator<Item = String>, prefix: &str) -> Vec<String> {
    options.filter(|o| o.starts_with(prefix)).collect()
}

/// Candidates for `word`, the `n`-th word (1-based, counting it) of a line
/// starting with `command`.
fn candidates_for(
    command: &str,
    words_before: usize,
    at_new_word: bool,
    word: &str,
    vocab: &Vocabulary,
) -> Vec<String> {
    let position = if at_new_word {
        words_before + 1
    } else {
        words_before
    };
    if command == "profile" && position == 2 {
        return filter(vocab.profiles.iter().cloned(), word);
    }
    if command == "dither" && position == 2 {
        return filter(vocab.presets.iter().cloned(), word);
    }
    if let Some((key, partial)) = word.split_once('=') {
        let values: Vec<String> = match key {
            "frame" => vec!["port".into(), "base".into(), "fixed".into()],
            "axis" => vec!["x".into(), "y".into(), "z".into()],
            "keep" => ["fx", "fy", "fz", "tx", "ty", "tz", "none", "all"]
                .map(String::from)
                .to_vec(),
            "limits" => vec!["default".into()],
            "progress" => vec!["off".into()],
            "profile" => vocab.profiles.clone(),
            _ => Vec::new(),
        };
        // Complete the last item of a comma list.
        let (done, last) = partial
            .rsplit_once(',')
            .map_or(("", partial), |(a, b)| (a, b));
        let lead = if done.is_empty() {
            format!("{key}=")
        } else {
            format!("{key}={done},")
        };
        return filter(values.into_iter(), last)
            .into_iter()
            .map(|v| format!("{lead}{v}"))
            .collect();
    }
    let keys: &[&str] = match command {
        "ptwl" => PTWL_KEYS,
        "rwe" => RWE_KEYS,
        "dither" => DITHER_KEYS,
        _ => &[],
    };
    filter(keys.iter().map(|k| format!("{k}=")), word)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vocab() -> Vocabulary {
        Vocabulary {
            profiles: vec!["default".into(), "peg".into(), "plug".into()],
            presets: vec!["torsional-push".into(), "translational-push".into()],
        }
    }

    fn typed(text: &str) -> CommandLine {
        let mut c = CommandLine::default();
        for ch in text.chars() {
            c.insert(ch);
        }
        c
    }

    #[test]
    fn completes_keywords_keys_profiles_and_values() {
        let mut c = typed("pt");
        c.complete(&vocab());
        assert_eq!(c.text(), "ptwl");
        let mut c = typed("ptwl fo");
        c.complete(&vocab());
        assert_eq!(c.text(), "ptwl force=");
        let mut c = typed("profile p");
        assert_eq!(c.complete(&vocab()), vec!["peg", "plug"]);
        assert_eq!(c.text(), "profile peg");
        c.complete(&vocab());
        assert_eq!(c.text(), "profile plug");
        let mut c = typed("rwe keep=fz,t");
        c.complete(&vocab());
        assert_eq!(c.text(), "rwe keep=fz,tx");
        let mut c = typed("dither tor");
        c.complete(&vocab());
        assert_eq!(c.text(), "dither torsional-push");
    }

    #[test]
    fn the_history_goes_back_and_returns_to_the_draft() {
        let mut c = CommandLine::default();
        c.remember("tare");
        c.remember("enable");
        c.set("ptw");
        c.browse(true);
        assert_eq!(c.text(), "enable");
        c.browse(true);
        assert_eq!(c.text(), "tare");
        c.browse(false);
        c.browse(false);
        assert_eq!(c.text(), "ptw");
    }
}
