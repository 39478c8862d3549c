//! What a skill upload carries: the skill in its compact wire form ([`Skill::to_compact`], in
//! binary chunks behind the upload's signed header, [`super::chunks`]) and the SHA-256 that names
//! it. The hash is, as before the compact form, that of the skill's JSON upload document
//! ([`Skill::upload_document`]); the vehicle decodes what it received, hashes the document it
//! decoded and refuses the upload unless the hashes agree.

use super::chunks::{chunk_count, Chunk};
use super::{AuthKey, Command, Message, SignedCommand};
use crate::learning::skill::Skill;
use crate::wire::keys;
use base64::engine::general_purpose::STANDARD;
use base64::Engine as _;
use serde::{Deserialize, Deserializer, Serialize, Serializer};
use thiserror::Error;

/// The compact wire form's bytes; standard padded base64 where it is kept in JSON (the ground's
/// journal), raw bytes in the chunks on the link.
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

    /// The upload's header command for skill `skill_id`.
    pub fn header(&self, skill_id: &str) -> Command {
        Command::UploadSkill {
            skill_id: skill_id.to_string(),
            sha256: self.sha256.clone(),
            bytes: self.skill.len(),
            chunks: chunk_count(self.skill.len()),
        }
    }

    /// Every message of the upload as command `command_id` to `vehicle`, signed with `key`: the
    /// header with sequence number `seq`, then each chunk.
    pub fn messages(
        &self,
        key: &AuthKey,
        vehicle: &str,
        skill_id: &str,
        command_id: &str,
        seq: u64,
    ) -> Vec<Message> {
        let header = SignedCommand::sign(key, vehicle, command_id, seq, self.header(skill_id));
        std::iter::once(Message::new(
            keys::cmd(vehicle, "upload_skill"),
            header.to_bytes(),
        ))
        .chain(
            Chunk::split(command_id, &self.skill.0)
                .iter()
                .map(|c| Message::new(keys::upload_chunk(vehicle), c.encode(key, vehicle))),
        )
        .collect()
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
    /// Bytes of the compact form.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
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
    use crate::wire::protocol::{Assembly, CommandGate, Verdict};

    #[test]
    fn an_upload_crosses_as_a_signed_header_and_chunks_and_opens_only_under_its_own_hash() {
        let demos = DemonstrationSet::bundled().unwrap();
        let (skill, _) = learn(&demos, &LearnParams::default()).unwrap();
        let upload = SkillUpload::of(&skill).unwrap();
        let key = AuthKey::from_bytes(&[3u8; 32]).unwrap();
        let messages = upload.messages(&key, "rov-1", "grip", "c1-1", 1);
        assert_eq!(
            messages.len(),
            1 + usize::from(chunk_count(upload.skill.len()))
        );
        let mut gate = CommandGate::new("rov-1", key.clone());
        let Verdict::Execute(header) = gate.check(&messages[0].payload) else {
            panic!("header refused")
        };
        let Command::UploadSkill {
            sha256,
            bytes,
            chunks,
            ..
        } = header.command
        else {
            panic!("{:?}", header.command)
        };
        let mut assembly = Assembly::new(bytes, chunks).unwrap();
        for m in messages[1..].iter().rev() {
            assert_eq!(m.key, "rov/rov-1/cmd/chunk");
            assembly
                .add(Chunk::decode(&m.payload, &key, "rov-1").unwrap())
                .unwrap();
        }
        let compact = CompactSkill(assembly.complete().unwrap());
        assert_eq!(compact, upload.skill);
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
        // Kept as base64 in JSON (the ground's journal).
        let text = serde_json::to_string(&compact).unwrap();
        assert_eq!(text.len(), compact.len().div_ceil(3) * 4 + 2);
        assert_eq!(
            serde_json::from_str::<CompactSkill>(&text).unwrap(),
            compact
        );
        let e = serde_json::from_str::<CompactSkill>("\"%%%\"").unwrap_err();
        assert!(e.to_string().contains("skill is not base64"), "{e}");
    }
}
