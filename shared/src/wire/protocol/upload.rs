//! What a skill upload carries: the skill in its compact wire form ([`Skill::to_compact`], base64
//! in the command's JSON) and the SHA-256 that names it. The hash is, as before the compact form,
//! that of the skill's JSON upload document ([`Skill::upload_document`]); the vehicle decodes what
//! it received, hashes the document it decoded and refuses the upload unless the hashes agree.

use crate::learning::skill::Skill;
use base64::engine::general_purpose::STANDARD;
use base64::Engine as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

/// The compact wire form's bytes; standard padded base64 in JSON.
#[derive(Clone, PartialEq, Eq)]
pub struct CompactSkill(pub Vec<u8>);

impl std::fmt::Debug for CompactSkill {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "CompactSkill({} bytes)", self.0.len())
    }
}

impl Serialize for CompactSkill {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&STANDARD.encode(&self.0))
    }
}

impl<'de> Deserialize<'de> for CompactSkill {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        let text = String::deserialize(d)?;
        STANDARD
            .decode(text.as_bytes())
            .map(CompactSkill)
            .map_err(|e| serde::de::Error::custom(format!("skill is not base64: {e}")))
    }
}

/// A skill ready to upload: what the command carries and the hash `execute` names it by.
#[derive(Debug, Clone, PartialEq)]
pub struct SkillUpload {
    pub sha256: String,
    pub skill: CompactSkill,
}

impl SkillUpload {
    pub fn of(skill: &Skill) -> serde_json::Result<Self> {
        let (_, sha256) = skill.upload_document()?;
        Ok(Self {
            sha256,
            skill: CompactSkill(skill.to_compact()),
        })
    }
}

/// Why the vehicle refused an upload (the reason in its `failed` result).
#[derive(Debug, Error, PartialEq)]
pub enum UploadError {
    #[error("skill does not load: {0}")]
    DoesNotLoad(String),
    #[error("skill content does not match its sha256")]
    HashMismatch,
}

impl CompactSkill {
    /// Characters it takes in the command's JSON (its base64 text).
    pub fn wire_len(&self) -> usize {
        self.0.len().div_ceil(3) * 4
    }

    /// Decodes the skill and checks it is the one `sha256` names.
    pub fn open(&self, sha256: &str) -> Result<Skill, UploadError> {
        let skill =
            Skill::from_compact(&self.0).map_err(|e| UploadError::DoesNotLoad(e.to_string()))?;
        let (_, sha) = skill
            .upload_document()
            .map_err(|e| UploadError::DoesNotLoad(e.to_string()))?;
        if sha != sha256 {
            return Err(UploadError::HashMismatch);
        }
        Ok(skill)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learning::demo::DemonstrationSet;
    use crate::learning::skill::{learn, LearnParams};
    use crate::wire::protocol::Command;

    #[test]
    fn an_upload_crosses_as_json_and_opens_only_under_its_own_hash() {
        let demos = DemonstrationSet::bundled().unwrap();
        let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
        let upload = SkillUpload::of(&skill).unwrap();
        let command = Command::UploadSkill {
            skill_id: "grip".into(),
            sha256: upload.sha256.clone(),
            skill: upload.skill.clone(),
        };
        let text = serde_json::to_string(&command).unwrap();
        let back: Command = serde_json::from_str(&text).unwrap();
        let Command::UploadSkill {
            sha256,
            skill: compact,
            ..
        } = back
        else {
            panic!("{text}")
        };
        assert_eq!(compact.open(&sha256).unwrap(), skill.without_band());
        assert_eq!(
            compact.open(&"0".repeat(64)),
            Err(UploadError::HashMismatch)
        );
        let mut damaged = compact.clone();
        damaged.0.truncate(100);
        assert!(matches!(
            damaged.open(&sha256),
            Err(UploadError::DoesNotLoad(e)) if e.contains("cut short")
        ));
        assert_eq!(
            upload.skill.wire_len(),
            STANDARD.encode(&upload.skill.0).len()
        );
        let not_base64 = text.replace(&STANDARD.encode(&upload.skill.0), "%%%");
        let e = serde_json::from_str::<Command>(&not_base64).unwrap_err();
        assert!(e.to_string().contains("skill is not base64"), "{e}");
    }
}
