// @ts-check
// The participant app (index.html): the screen of each kind of step, and the start. The server
// decides every step; participant.js shows the step it is given, and the screens (screens/) post
// what the participant did.

import { startPage } from './participant.js';
import { start } from './screens/join.js';
import { consent } from './screens/consent.js';
import { instructions } from './screens/instructions.js';
import { preference } from './screens/preference.js';
import { attentionCheck, queryScreen } from './screens/query.js';
import { comprehension } from './screens/comprehension.js';
import { questionnaire } from './screens/questionnaire.js';
import { breakScreen } from './screens/break.js';
import { likert, ranking } from './screens/inspect.js';
import { behaviour, rewardBreak, rewardQuery } from './screens/reward.js';
import { done } from './screens/done.js';

startPage({
  consent, instructions, comprehension, preference, query: queryScreen, attention_check: attentionCheck, questionnaire, break: breakScreen, likert, ranking,
  reward_query: rewardQuery, reward_break: rewardBreak, behaviour, done,
}, start);
