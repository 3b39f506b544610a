//! One pager for every List RPC: the storage layer fetches one row more
//! than the page size; [`Page::of`] cuts the page and makes the next
//! token from the last row kept (empty when there is no next page).

/// One page of a listing.
#[derive(Debug, Clone, PartialEq)]
pub struct Page<T> {
    /// The rows of this page.
    pub items: Vec<T>,
    /// Token of the next page; empty on the last page.
    pub next_token: String,
}

/// Page size with a default (50) and a cap (1000).
pub fn page_size(requested: u32) -> u32 {
    match requested {
        0 => 50,
        n => n.min(1000),
    }
}

impl<T> Page<T> {
    /// The page from `rows` (up to `size + 1` fetched), with the next
    /// token made by `token` from the last row of the page.
    pub fn of(mut rows: Vec<T>, size: u32, token: impl Fn(&T) -> String) -> Self {
        let next_token = if rows.len() > size as usize {
            rows.truncate(size as usize);
            rows.last().map(&token).unwrap_or_default()
        } else {
            String::new()
        };
        Self {
            items: rows,
            next_token,
        }
    }

    /// The same page with every row converted.
    pub fn map<U>(self, f: impl FnMut(T) -> U) -> Page<U> {
        Page {
            items: self.items.into_iter().map(f).collect(),
            next_token: self.next_token,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_page_has_a_token_and_the_last_has_none() {
        let p = Page::of(vec![1, 2, 3], 2, i32::to_string);
        assert_eq!((p.items, p.next_token.as_str()), (vec![1, 2], "2"));
        let p = Page::of(vec![1, 2], 2, i32::to_string);
        assert_eq!((p.items, p.next_token.as_str()), (vec![1, 2], ""));
        assert_eq!(page_size(0), 50);
        assert_eq!(page_size(5000), 1000);
    }
}
