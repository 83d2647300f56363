//! Enums named in pipeline.toml, partitions and tables: one spelling per
//! variant, given once, from which `name()`, `FromStr` and `Display` follow
//! (serde's spelling is given beside it and tested to agree).

/// A name that is none of an enum's variants.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown {what} `{value}`; expected {expected}")]
pub struct UnknownName {
    pub what: &'static str,
    pub value: String,
    /// The accepted names, as a list for a sentence (`a, b or c`).
    pub expected: String,
}

/// `a`, `a or b`, `a, b or c`.
pub fn one_of(names: &[&str]) -> String {
    match names {
        [] => String::new(),
        [one] => one.to_string(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// Implements `ALL`, `name()`, `FromStr` (exact spelling) and `Display`
/// for a fieldless enum: `named!(Type, "what", [Variant => "name", ...]);`
#[macro_export]
macro_rules! named {
    ($t:ty, $what:literal, [$($v:ident => $n:literal),+ $(,)?]) => {
        impl $t {
            /// Every variant, in declaration order.
            pub const ALL: &'static [$t] = &[$(<$t>::$v),+];

            /// The variant's one spelling.
            pub fn name(self) -> &'static str {
                match self {
                    $(<$t>::$v => $n),+
                }
            }
        }

        impl std::str::FromStr for $t {
            type Err = $crate::names::UnknownName;
            fn from_str(s: &str) -> Result<Self, Self::Err> {
                match s {
                    $($n => Ok(<$t>::$v),)+
                    _ => Err($crate::names::UnknownName {
                        what: $what,
                        value: s.to_string(),
                        expected: $crate::names::one_of(&[$($n),+]),
                    }),
                }
            }
        }

        impl std::fmt::Display for $t {
            fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str(self.name())
            }
        }
    };
}

#[cfg(test)]
mod tests {
    use crate::feedback::FeedbackType;
    use crate::study::{DomainName, Method, OracleKind};

    /// Each enum's `name()` is what serde writes and reads, and `FromStr`
    /// takes exactly it back.
    fn agree<T>(all: &[T])
    where
        T: Copy + PartialEq + std::fmt::Debug + std::fmt::Display + std::str::FromStr + serde::Serialize,
        T: serde::de::DeserializeOwned,
        <T as std::str::FromStr>::Err: std::fmt::Debug,
    {
        for &v in all {
            let name = v.to_string();
            assert_eq!(
                serde_json::to_value(v).unwrap(),
                serde_json::Value::String(name.clone())
            );
            assert_eq!(serde_json::from_value::<T>(name.clone().into()).unwrap(), v);
            assert_eq!(name.parse::<T>().unwrap(), v);
            assert!(name.to_uppercase().parse::<T>().is_err() || name.to_uppercase() == name);
        }
    }

    #[test]
    fn names_serde_and_from_str_agree() {
        agree(FeedbackType::ALL);
        agree(Method::ALL);
        agree(OracleKind::ALL);
        agree(DomainName::ALL);
        let e = "RA".parse::<FeedbackType>().unwrap_err().to_string();
        assert_eq!(
            e,
            "unknown feedback type `RA`; expected R-A, R-AM, D-A, D-AM or C"
        );
        let e = "pong".parse::<DomainName>().unwrap_err().to_string();
        assert_eq!(e, "unknown domain `pong`; expected catcher or flappy");
    }
}
