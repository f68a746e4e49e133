/* hal.h on a NUCLEO-F446RE (STM32F446RE), register-level.  Pins and wiring:
 * docs/firmware.md, "Wiring".
 *
 *   clock   HSE 8 MHz from the ST-LINK's MCO (bypass; HSI 16 MHz if it is absent) ->
 *           PLL 168 MHz; APB1 42 MHz (its timers 84 MHz), APB2 84 MHz
 *   time    TIM5, 32 bits at 1 MHz, extended to 64 bits in hal_time_us()
 *   CAN     bxCAN1 on PB8 (RX) / PB9 (TX), AF9, to an external transceiver; every ID
 *           accepted (the core counts strangers), FIFO 0 drained by its interrupt
 *   serial  USART2 on PA2 (TX) / PA3 (RX), AF7: the ST-LINK's virtual COM port
 *   PWM     TIM3 CH1 PA6 (pos wire), CH2 PA7 (neg wire), AF2
 *   encoder TIM2 CH1 PA0 / CH2 PA1, AF1, quadrature x4 (counts from power-up)
 *   relay   PA8, push-pull, high = closed (power on)
 *   temps   ADC1 IN4 PA4 (pos), IN8 PB0 (neg): NTC thermistor to ground, series resistor
 *           to 3.3 V */
#include "board.h"

#include <stdbool.h>

#include "hal.h"
#include "rig_config.h"
#include "rig_core.h"
#include "rig_main.h"
#include "stm32f446.h"

/* -- the thermistors: a documented config block (their data sheet's values) ------------ */
#define NTC_R25_OHM 10000.0f           /* resistance at 25 °C */
#define NTC_BETA_K 3950.0f             /* B25/85 */
#define NTC_SERIES_OHM 10000.0f        /* the divider's resistor to 3.3 V */
#define ADC_VALID_MIN 16u              /* below: shorted; above ADC_VALID_MAX: open */
#define ADC_VALID_MAX 4079u
#define PWM_HZ 20000u                  /* heater PWM frequency */

#define SYSCLK_HZ 168000000u
#define APB1_HZ 42000000u
#define APB1_TIMER_HZ 84000000u
#define CAN_TQ_PER_BIT 14u             /* 1 sync + 11 + 2: sample point 85.7 % */
_Static_assert(APB1_HZ % (CAN_TQ_PER_BIT * RIG_CFG_CAN_BITRATE) == 0u,
               "bus.bitrate: 42 MHz / 14 must be a multiple of it (1M, 500k, 250k, 125k)");
_Static_assert(168u * RIG_CFG_PERIOD_US <= (1u << 24), "rig.rate_Hz: SysTick's 24 bits");

#define PWM_ARR (APB1_TIMER_HZ / PWM_HZ)
#define RELAY_PIN 8u

/* -- clock --------------------------------------------------------------------------- */
static void clock_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_PWR;
    PWR->CR |= PWR_CR_VOS_SCALE1;
    RCC->CR |= RCC_CR_HSEBYP | RCC_CR_HSEON;
    uint32_t wait = 100000u;
    while (!(RCC->CR & RCC_CR_HSERDY) && --wait) {
    }
    bool hse = (RCC->CR & RCC_CR_HSERDY) != 0u;
    /* VCO input 2 MHz (HSE / 4 or HSI / 8), x168 = 336 MHz; P / 2 = 168 MHz, Q / 7 */
    RCC->PLLCFGR = (hse ? 4u : 8u) | 168u << 6 | 0u << 16 | (hse ? RCC_PLLCFGR_SRC_HSE : 0u) |
                   7u << 24 | 2u << 28;
    FLASH->ACR = FLASH_ACR_LATENCY_5WS | FLASH_ACR_PRFTEN | FLASH_ACR_ICEN | FLASH_ACR_DCEN;
    RCC->CFGR = RCC_CFGR_PPRE1_DIV4 | RCC_CFGR_PPRE2_DIV2;
    RCC->CR |= RCC_CR_PLLON;
    while (!(RCC->CR & RCC_CR_PLLRDY)) {
    }
    RCC->CFGR |= RCC_CFGR_SW_PLL;
    while ((RCC->CFGR & RCC_CFGR_SWS_MASK) != RCC_CFGR_SWS_PLL) {
    }
}

static void pin(gpio_t *port, unsigned n, unsigned mode, unsigned af)
{
    port->MODER = (port->MODER & ~(3u << (2u * n))) | mode << (2u * n);
    port->OSPEEDR |= 2u << (2u * n);
    port->AFR[n / 8u] = (port->AFR[n / 8u] & ~(15u << (4u * (n % 8u)))) | af << (4u * (n % 8u));
}

/* -- time ------------------------------------------------------------------------------ */
static uint64_t time_high;
static uint32_t time_last;

uint64_t hal_time_us(void)
{
    uint32_t now = TIM5->CNT;
    if (now < time_last) {
        time_high += 1ull << 32;       /* called at least every period: sees every wrap */
    }
    time_last = now;
    return (time_high | now) + 1u;     /* never 0 */
}

static uint64_t widen_us(uint32_t t32)  /* a 32-bit stamp of the last 71 minutes */
{
    uint64_t now = hal_time_us();
    return now - (uint32_t)((uint32_t)(now - 1u) - t32);
}

/* -- CAN: FIFO 0 drained by its interrupt into a ring, with arrival stamps ----------- */
#define CAN_RING 16u
static struct {
    rig_frame_t frame;
    uint32_t t32;
} can_ring[CAN_RING];
static volatile uint32_t can_head, can_tail, can_overruns;

void CAN1_RX0_IRQHandler(void)
{
    while (CAN1->RF0R & CAN_RF0R_FMP0) {
        can_rx_mailbox_t *mb = &CAN1->RX[0];
        uint32_t head = can_head;
        if (head - can_tail < CAN_RING) {
            rig_frame_t *f = &can_ring[head % CAN_RING].frame;
            uint32_t rir = mb->RIR, lo = mb->RDLR, hi = mb->RDHR;
            f->extended = (rir & CAN_RIR_IDE) != 0u;
            f->id = f->extended ? rir >> 3 : rir >> 21;
            f->len = (rir & CAN_RIR_RTR) ? 0u : (uint8_t)(mb->RDTR & 15u);
            for (int i = 0; i < 4; i++) {
                f->data[i] = (uint8_t)(lo >> (8 * i));
                f->data[4 + i] = (uint8_t)(hi >> (8 * i));
            }
            can_ring[head % CAN_RING].t32 = TIM5->CNT;
            __asm volatile("" ::: "memory");
            can_head = head + 1u;
        } else {
            can_overruns++;
        }
        CAN1->RF0R = CAN_RF0R_RFOM0;
    }
}

bool hal_can_recv(rig_rx_t *rx)
{
    uint32_t tail = can_tail;
    if (tail == can_head) {
        return false;
    }
    rx->frame = can_ring[tail % CAN_RING].frame;
    rx->t_us = widen_us(can_ring[tail % CAN_RING].t32);
    __asm volatile("" ::: "memory");
    can_tail = tail + 1u;
    return true;
}

bool hal_can_send(const rig_frame_t *f)
{
    for (unsigned n = 0; n < 3u; n++) {
        if (!(CAN1->TSR & CAN_TSR_TME(n))) {
            continue;
        }
        can_tx_mailbox_t *mb = &CAN1->TX[n];
        mb->TDTR = f->len & 15u;
        mb->TDLR = (uint32_t)f->data[0] | (uint32_t)f->data[1] << 8 |
                   (uint32_t)f->data[2] << 16 | (uint32_t)f->data[3] << 24;
        mb->TDHR = (uint32_t)f->data[4] | (uint32_t)f->data[5] << 8 |
                   (uint32_t)f->data[6] << 16 | (uint32_t)f->data[7] << 24;
        mb->TIR = (f->extended ? f->id << 3 | CAN_TIR_IDE : f->id << 21) | CAN_TIR_TXRQ;
        return true;
    }
    return false;                       /* three frames still queued: the bus is stuck */
}

static void can_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_CAN1;
    pin(GPIOB, 8u, GPIO_MODE_AF, 9u);
    pin(GPIOB, 9u, GPIO_MODE_AF, 9u);
    CAN1->MCR = CAN_MCR_INRQ;           /* out of sleep, into initialisation */
    for (uint32_t wait = 100000u; !(CAN1->MSR & CAN_MSR_INAK) && wait; wait--) {
    }
    CAN1->MCR = CAN_MCR_INRQ | CAN_MCR_ABOM | CAN_MCR_TXFP;   /* bus-off recovers; FIFO order */
    CAN1->BTR = CAN_BTR(APB1_HZ / (CAN_TQ_PER_BIT * RIG_CFG_CAN_BITRATE), 11u, 2u, 1u);
    CAN1->FMR |= CAN_FMR_FINIT;
    CAN1->FA1R = 0u;
    CAN1->FM1R = 0u;                    /* bank 0: mask mode, */
    CAN1->FS1R = 1u;                    /* 32 bits, */
    CAN1->FFA1R = 0u;                   /* to FIFO 0, */
    CAN1->FILTER[0].FR1 = 0u;           /* mask 0: every ID */
    CAN1->FILTER[0].FR2 = 0u;
    CAN1->FA1R = 1u;
    CAN1->FMR &= ~CAN_FMR_FINIT;
    CAN1->IER = CAN_IER_FMPIE0;
    CAN1->MCR &= ~CAN_MCR_INRQ;         /* joins the bus after 11 recessive bits: not waited */
    NVIC_ISER[IRQ_CAN1_RX0 / 32u] = 1u << (IRQ_CAN1_RX0 % 32u);
}

/* -- serial: USART2, both directions through interrupt-driven rings ------------------- */
#define SER_RING 256u
static volatile uint8_t ser_rx[SER_RING], ser_tx[SER_RING];
static volatile uint32_t ser_rx_head, ser_rx_tail, ser_tx_head, ser_tx_tail, ser_overruns;

void USART2_IRQHandler(void)
{
    uint32_t sr = USART2->SR;
    if (sr & (USART_SR_RXNE | USART_SR_ORE)) {
        uint8_t b = (uint8_t)USART2->DR;   /* reading DR clears RXNE and ORE */
        if (ser_rx_head - ser_rx_tail < SER_RING) {
            ser_rx[ser_rx_head % SER_RING] = b;
            ser_rx_head++;
        } else {
            ser_overruns++;
        }
    }
    if ((sr & USART_SR_TXE) && (USART2->CR1 & USART_CR1_TXEIE)) {
        if (ser_tx_tail != ser_tx_head) {
            USART2->DR = ser_tx[ser_tx_tail % SER_RING];
            ser_tx_tail++;
        } else {
            USART2->CR1 &= ~USART_CR1_TXEIE;
        }
    }
}

size_t hal_serial_recv(uint8_t *buf, size_t cap)
{
    size_t n = 0;
    while (n < cap && ser_rx_tail != ser_rx_head) {
        buf[n++] = ser_rx[ser_rx_tail % SER_RING];
        ser_rx_tail++;
    }
    return n;
}

size_t hal_serial_send(const uint8_t *buf, size_t n)
{
    size_t k = 0;
    while (k < n && ser_tx_head - ser_tx_tail < SER_RING) {
        ser_tx[ser_tx_head % SER_RING] = buf[k++];
        ser_tx_head++;
    }
    USART2->CR1 |= USART_CR1_TXEIE;
    return k;
}

static void serial_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_USART2;
    pin(GPIOA, 2u, GPIO_MODE_AF, 7u);
    pin(GPIOA, 3u, GPIO_MODE_AF, 7u);
    USART2->BRR = (APB1_HZ + RIG_CFG_SERIAL_BAUD / 2u) / RIG_CFG_SERIAL_BAUD;  /* 16x */
    USART2->CR1 = USART_CR1_UE | USART_CR1_TE | USART_CR1_RE | USART_CR1_RXNEIE;
    NVIC_ISER[IRQ_USART2 / 32u] = 1u << (IRQ_USART2 % 32u);
}

/* -- heaters, relay, encoder ------------------------------------------------------------ */
void hal_pwm_set(int wire, uint16_t duty_e4)
{
    uint32_t d = duty_e4 > RIG_DUTY_FULL ? RIG_DUTY_FULL : duty_e4;
    uint32_t ccr = (d * PWM_ARR + RIG_DUTY_FULL / 2u) / RIG_DUTY_FULL;
    if (wire == RIG_WIRE_POS) {
        TIM3->CCR1 = ccr;
    } else {
        TIM3->CCR2 = ccr;
    }
}

void hal_relay_set(bool open)
{
    GPIOA->BSRR = open ? 1u << (RELAY_PIN + 16u) : 1u << RELAY_PIN;
}

int32_t hal_encoder_counts(void)
{
    return (int32_t)TIM2->CNT;
}

static void timers_init(void)
{
    RCC->APB1ENR |= RCC_APB1ENR_TIM2 | RCC_APB1ENR_TIM3 | RCC_APB1ENR_TIM5;
    TIM5->PSC = APB1_TIMER_HZ / 1000000u - 1u;       /* 1 MHz */
    TIM5->ARR = 0xFFFFFFFFu;
    TIM5->EGR = TIM_EGR_UG;
    TIM5->CR1 = TIM_CR1_CEN;

    pin(GPIOA, 6u, GPIO_MODE_AF, 2u);
    pin(GPIOA, 7u, GPIO_MODE_AF, 2u);
    TIM3->PSC = 0u;
    TIM3->ARR = PWM_ARR - 1u;
    TIM3->CCR1 = TIM3->CCR2 = 0u;
    TIM3->CCMR1 = TIM_CCMR1_OC1M_PWM1 | TIM_CCMR1_OC1PE | TIM_CCMR1_OC2M_PWM1 | TIM_CCMR1_OC2PE;
    TIM3->CCER = TIM_CCER_CC1E | TIM_CCER_CC2E;
    TIM3->CR1 = TIM_CR1_ARPE;
    TIM3->EGR = TIM_EGR_UG;
    TIM3->CR1 |= TIM_CR1_CEN;

    pin(GPIOA, 0u, GPIO_MODE_AF, 1u);
    pin(GPIOA, 1u, GPIO_MODE_AF, 1u);
    TIM2->ARR = 0xFFFFFFFFu;
    TIM2->CCMR1 = TIM_CCMR1_CC1S_TI1 | TIM_CCMR1_IC1F(3u) | TIM_CCMR1_CC2S_TI2 | TIM_CCMR1_IC2F(3u);
    TIM2->SMCR = TIM_SMCR_SMS_ENCODER3;
    TIM2->CNT = 0u;
    TIM2->CR1 = TIM_CR1_CEN;
}

/* -- temperatures ------------------------------------------------------------------------ */
static float ln_f(float x)             /* natural log for x > 0, |error| < 2e-6; no libm */
{
    union { float f; uint32_t u; } v = {x};
    int e = (int)((v.u >> 23) & 0xFFu) - 127;
    v.u = (v.u & 0x007FFFFFu) | 0x3F800000u;         /* mantissa in [1, 2) */
    float s = (v.f - 1.0f) / (v.f + 1.0f), s2 = s * s;
    float series = s * (2.0f + s2 * (2.0f / 3.0f + s2 * (2.0f / 5.0f + s2 * (2.0f / 7.0f +
                                                                            s2 * (2.0f / 9.0f)))));
    return (float)e * 0.69314718f + series;
}

static uint32_t adc_read(unsigned channel)
{
    ADC1->SQR3 = channel;
    ADC1->CR2 |= ADC_CR2_SWSTART;
    while (!(ADC1->SR & ADC_SR_EOC)) {
    }
    return ADC1->DR & 0xFFFu;
}

bool hal_temperature_mK(int wire, int32_t *mK)
{
    uint32_t code = adc_read(wire == RIG_WIRE_POS ? 4u : 8u);
    *mK = 0;
    if (code < ADC_VALID_MIN || code > ADC_VALID_MAX) {
        return false;                   /* open or shorted: no reading */
    }
    float r = NTC_SERIES_OHM * (float)code / (float)(4095u - code);
    float t_K = 1.0f / (1.0f / 298.15f + ln_f(r / NTC_R25_OHM) / NTC_BETA_K);
    *mK = (int32_t)((t_K - RIG_CFG_AMBIENT_K) * 1000.0f);
    return true;
}

static void adc_init(void)
{
    RCC->APB2ENR |= RCC_APB2ENR_ADC1;
    pin(GPIOA, 4u, GPIO_MODE_ANALOG, 0u);
    pin(GPIOB, 0u, GPIO_MODE_ANALOG, 0u);
    ADC_CCR = ADC_CCR_ADCPRE_DIV4;      /* 21 MHz */
    ADC1->SMPR2 = 4u << (3u * 4u) | 4u << (3u * 8u);   /* 84 cycles: a thermistor's impedance */
    ADC1->CR2 = ADC_CR2_ADON;
}

/* -- the tick and the watchdog ----------------------------------------------------------- */
static volatile uint32_t ticks;

void SysTick_Handler(void)
{
    ticks++;
}

bool board_wait_event(void)
{
    static uint32_t seen;
    /* interrupts masked around the test and the sleep: an interrupt that comes between
     * them stays pending and ends the wfi at once, instead of being slept through (which
     * would hold a tick up to the next interrupt) */
    __asm volatile("cpsid i" ::: "memory");
    if (ticks == seen && can_tail == can_head && ser_rx_tail == ser_rx_head) {
        __asm volatile("wfi");
    }
    __asm volatile("cpsie i" ::: "memory");   /* the interrupt that woke it runs here */
    if (ticks == seen) {
        return false;                        /* a frame (or a byte) came in: receive it */
    }
    seen = ticks;
    IWDG->KR = 0xAAAAu;                 /* the loop is alive */
    return true;
}

void board_safe_outputs(void)           /* heaters off, relay open: from a fault handler */
{
    TIM3->CCR1 = TIM3->CCR2 = 0u;
    GPIOA->BSRR = 1u << (RELAY_PIN + 16u);
}

void board_init(void)
{
    clock_init();
    RCC->AHB1ENR |= RCC_AHB1ENR_GPIOA | RCC_AHB1ENR_GPIOB;
    GPIOA->BSRR = 1u << (RELAY_PIN + 16u);          /* relay open until the core says */
    pin(GPIOA, RELAY_PIN, GPIO_MODE_OUT, 0u);
    timers_init();
    adc_init();
    if (RIG_CFG_LINKS & RIG_LINK_CAN) {
        can_init();
    }
    if (RIG_CFG_LINKS & RIG_LINK_SERIAL) {
        serial_init();
    }
    DBGMCU_APB1_FZ |= DBGMCU_APB1_FZ_IWDG;          /* stopped while a debugger halts */
    IWDG->KR = 0x5555u;                 /* unlock PR and RLR */
    IWDG->PR = 0u;                      /* LSI 32 kHz / 4 */
    IWDG->RLR = 160u;                   /* 20 ms: a hung loop resets, the pins float off */
    while (IWDG->SR) {
    }
    IWDG->KR = 0xAAAAu;
    IWDG->KR = 0xCCCCu;                 /* start: from now on only a reset stops it */
    SYSTICK->LOAD = (SYSCLK_HZ / 1000000u) * RIG_CFG_PERIOD_US - 1u;
    SYSTICK->VAL = 0u;
    SYSTICK->CTRL = 7u;                 /* processor clock, interrupt, enable */
}
