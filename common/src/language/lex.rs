//! Splitting a line into words, `key=value` pairs and comma-separated items,
//! each with the 1-based character column it starts at, so every error can
//! point at what the operator typed.

/// A piece of a line and the 1-based character column where it starts
/// (characters, not bytes: `N·m` is three columns wide).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Word<'a> {
    /// The text as written.
    pub text: &'a str,
    /// 1-based character column of its first character.
    pub column: usize,
}

impl<'a> Word<'a> {
    /// The part of this word from byte `start` (a char boundary) to `end`.
    fn slice(&self, start: usize, end: usize) -> Word<'a> {
        Word {
            text: &self.text[start..end],
            column: self.column + self.text[..start].chars().count(),
        }
    }
}

/// The part of `line` before its comment: `#` starts a comment anywhere,
/// since no value of the language can contain one.
pub(crate) fn strip_comment(line: &str) -> &str {
    line.split_once('#').map_or(line, |(code, _)| code)
}

/// The whitespace-separated words of `line`, comment excluded.
pub(crate) fn split_words(line: &str) -> Vec<Word<'_>> {
    let code = strip_comment(line);
    let mut words = Vec::new();
    let mut start: Option<(usize, usize)> = None;
    for (column, (byte, c)) in code.char_indices().enumerate() {
        match (c.is_whitespace(), start) {
            (true, Some((b, col))) => {
                words.push(Word {
                    text: &code[b..byte],
                    column: col,
                });
                start = None;
            }
            (false, None) => start = Some((byte, column + 1)),
            _ => {}
        }
    }
    if let Some((b, col)) = start {
        words.push(Word {
            text: &code[b..],
            column: col,
        });
    }
    words
}

/// `key=value` split at its first `=`; `None` for a bare word.
pub(crate) fn split_pair<'a>(word: &Word<'a>) -> Option<(Word<'a>, Word<'a>)> {
    let eq = word.text.find('=')?;
    Some((word.slice(0, eq), word.slice(eq + 1, word.text.len())))
}

/// The comma-separated items of a value (`2mm,0.03rad`); empty items are
/// kept so the parser can report them.
pub(crate) fn split_items<'a>(value: &Word<'a>) -> Vec<Word<'a>> {
    let mut items = Vec::new();
    let mut start = 0;
    for (byte, c) in value.text.char_indices() {
        if c == ',' {
            items.push(value.slice(start, byte));
            start = byte + 1;
        }
    }
    items.push(value.slice(start, value.text.len()));
    items
}

#[cfg(test)]
mod tests {
    use super::*;

    fn w(text: &str, column: usize) -> Word<'_> {
        Word { text, column }
    }

    #[test]
    fn words_carry_character_columns() {
        let line = "  ptwl\tz=30mm  until=1N,0.2N·m x=1mm # comment x=2";
        let words = split_words(line);
        assert_eq!(
            words,
            [
                w("ptwl", 3),
                w("z=30mm", 8),
                w("until=1N,0.2N·m", 16),
                w("x=1mm", 32),
            ]
        );
        assert!(split_words("   # only a comment").is_empty());
        assert!(split_words("").is_empty());
        assert_eq!(split_words("abort#now"), [w("abort", 1)]);
    }

    #[test]
    fn pairs_and_items_keep_their_columns() {
        let word = split_words("rwe until=1N·m,0.2N·m")[1];
        let (key, value) = split_pair(&word).unwrap();
        assert_eq!((key, value), (w("until", 5), w("1N·m,0.2N·m", 11)));
        assert_eq!(split_items(&value), [w("1N·m", 11), w("0.2N·m", 16)]);
        let odd = w("tol=,2mm,", 1);
        let (_, v) = split_pair(&odd).unwrap();
        assert_eq!(split_items(&v), [w("", 5), w("2mm", 6), w("", 10)]);
        assert_eq!(split_pair(&w("torsional-push", 8)), None);
        assert_eq!(split_pair(&w("=5mm", 4)), Some((w("", 4), w("5mm", 5))));
    }
}
