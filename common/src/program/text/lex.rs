//! Tokens of a program's control lines (`program`, `state`, `on`, `else`,
//! `wait`): words, operators and quoted reasons, each with its column, so
//! `tz>0.5Nm` and `tz > 0.5Nm` read alike. Command lines are not
//! tokenised here: they go to the command language's own lexer.

/// What a token is.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Kind {
    /// A name, keyword, number or quantity.
    Word,
    /// One of `( ) , = < > <= >= ->`.
    Symbol,
    /// A `"quoted"` reason, quotes removed.
    Text,
}

/// A token and the 1-based character column where it starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Token<'a> {
    pub kind: Kind,
    pub text: &'a str,
    pub column: usize,
}

impl Token<'_> {
    /// True for the word or symbol `text`.
    pub fn is(&self, text: &str) -> bool {
        self.kind != Kind::Text && self.text == text
    }
}

/// A quote left open, at its column.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Unterminated(pub usize);

const SINGLE: &[char] = &['(', ')', ',', '=', '<', '>'];

/// The tokens of `line` up to its comment.
pub(super) fn tokens(line: &str) -> Result<Vec<Token<'_>>, Unterminated> {
    let chars: Vec<(usize, char)> = line.char_indices().collect();
    let byte = |i: usize| chars.get(i).map_or(line.len(), |c| c.0);
    let mut out = Vec::new();
    let mut i = 0;
    while i < chars.len() {
        let c = chars[i].1;
        let next = chars.get(i + 1).map(|c| c.1);
        let start = i;
        let kind = if c.is_whitespace() {
            i += 1;
            continue;
        } else if c == '#' {
            break;
        } else if c == '"' {
            let close = (i + 1..chars.len()).find(|&j| chars[j].1 == '"');
            let close = close.ok_or(Unterminated(i + 1))?;
            out.push(Token {
                kind: Kind::Text,
                text: &line[byte(i + 1)..byte(close)],
                column: i + 1,
            });
            i = close + 1;
            continue;
        } else if ((c == '<' || c == '>') && next == Some('=')) || (c == '-' && next == Some('>')) {
            i += 2;
            Kind::Symbol
        } else if SINGLE.contains(&c) {
            i += 1;
            Kind::Symbol
        } else {
            while i < chars.len() && is_word_char(&chars, i) {
                i += 1;
            }
            Kind::Word
        };
        out.push(Token {
            kind,
            text: &line[byte(start)..byte(i)],
            column: start + 1,
        });
    }
    Ok(out)
}

fn is_word_char(chars: &[(usize, char)], i: usize) -> bool {
    let c = chars[i].1;
    let arrow = c == '-' && chars.get(i + 1).is_some_and(|n| n.1 == '>');
    !(c.is_whitespace() || SINGLE.contains(&c) || c == '#' || c == '"' || arrow)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn texts(line: &str) -> Vec<(&str, usize)> {
        tokens(line)
            .unwrap()
            .iter()
            .map(|t| (t.text, t.column))
            .collect()
    }

    #[test]
    fn operators_split_words_with_or_without_spaces() {
        assert_eq!(
            texts("on threshold if abs(fy)<=2N->next"),
            vec![
                ("on", 1),
                ("threshold", 4),
                ("if", 14),
                ("abs", 17),
                ("(", 20),
                ("fy", 21),
                (")", 23),
                ("<=", 24),
                ("2N", 26),
                ("->", 28),
                ("next", 30)
            ]
        );
        assert_eq!(
            texts("tz > -0.5Nm"),
            vec![("tz", 1), (">", 4), ("-0.5Nm", 6)]
        );
    }

    #[test]
    fn a_reason_is_quoted_and_a_comment_ends_the_line() {
        let t = tokens(r#"else -> failure "no contact" # why"#).unwrap();
        assert_eq!(t[3].kind, Kind::Text);
        assert_eq!((t[3].text, t[3].column), ("no contact", 17));
        assert_eq!(t.len(), 4);
        assert_eq!(tokens(r#"-> failure "open"#), Err(Unterminated(12)));
    }
}
